"""Running a triflex node as a process: ``main(args=None)`` of every node.

Follows the shape of ros2/demos ``demo_nodes_py``: init, build the node,
spin, and on Ctrl-C or an external shutdown (SIGTERM) destroy the node and
shut down.  A node refused at start-up (a bad parameter) logs why and the
process exits with status 2 instead of a traceback.

Ctrl-C (SIGINT) and SIGTERM (how ``scripts/run.sh`` stops the nodes once the
monitor has ended) stop the spin loop between two callbacks rather than as a
``KeyboardInterrupt`` or a context shut down wherever the node happens to be: a
callback always runs to its end, so what it records (the monitor's CSV row and
its sample count, say) is never left half done, and the context is still up
for the node's last diagnostics and for its reliable readers to take what it
sent (:func:`flush_publishers`) before the process goes.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from typing import Callable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from triflex_core.control import ParameterError
from triflex_core.csvlog import LINK_LOST
from triflex_ros.params import StartupError

__all__ = ['make_executor', 'spin', 'flush_publishers', 'finish_node', 'FinalReport',
           'run_node']

#: Environment variable choosing the executor: ``single`` or ``events``.
EXECUTOR_ENV = 'TRIFLEX_EXECUTOR'


def make_executor(context=None, kind: Optional[str] = None):
    """Return rclpy's EventsExecutor, or a SingleThreadedExecutor if asked for.

    ``kind`` defaults to the ``TRIFLEX_EXECUTOR`` environment variable
    (``events`` when unset).
    """
    kind = kind or os.environ.get(EXECUTOR_ENV, 'events')
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor(context=context)
    if kind != 'single':
        raise ValueError(f'{EXECUTOR_ENV} must be single or events, got {kind!r}')
    return SingleThreadedExecutor(context=context)


def spin(executor, until: Optional[Future] = None, poll: float = 0.1,
         stop: Optional[threading.Event] = None) -> None:
    """Spin ``executor`` until its context shuts down, ``until`` is done or ``stop`` is set.

    ``stop`` is checked between callbacks, at least every ``poll`` s.

    Driven by ``spin_once`` in a loop, which also works for the
    EventsExecutor (whose ``spin()`` has been seen to hang with the PyPI
    wheels).
    """
    context = executor.context
    while (context.ok() and (until is None or not until.done())
           and (stop is None or not stop.is_set())):
        executor.spin_once(timeout_sec=poll)


#: Wall time a node that ends (by itself, SIGINT or SIGTERM) gives its reliable readers to
#: take what it sent (s).  Each reader's acknowledgement comes with the writer's next
#: heartbeat (Fast DDS 2.14's ``wait_for_all_acked`` sends none itself): 50 ms with
#: scripts/lib/fastdds_localhost.xml, so a flush takes tens of ms while the readers keep
#: up.  The limit is for a reader that lags (the recorder, at the lowest priority, on a
#: machine busy with other work): what it has not acknowledged when the process exits is
#: lost to it.  Under the 5 s a run gives a node between SIGTERM and SIGKILL.
FLUSH_TIMEOUT = 3.0


def flush_publishers(node: Node, timeout: float = FLUSH_TIMEOUT) -> bool:
    """Wait until every reliable reader has acknowledged what ``node`` published.

    A process that exits drops its writers' history, so what a slow reader (the recorder,
    at a low priority) had not yet taken would be lost; ``timeout`` seconds of wall time
    in all, for every publisher together.  True if everything was acknowledged.
    """
    from rclpy.duration import Duration
    deadline = time.monotonic() + timeout
    acked = True
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        try:
            acked = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and acked
        except Exception:       # a publisher already destroyed: nothing of it to wait for
            pass
    return acked


class FinalReport:
    """Mixin of a node whose diagnostics say ``ended`` once it ends (:func:`run_node`).

    The node has ``_publish_diagnostics()``, whose message reads :attr:`ended`.
    """

    #: Set by :meth:`publish_final` as the node ends.
    ended = False

    def publish_final(self) -> None:
        """Publish the last diagnostics, as the node ends: its message says ``ended``."""
        self.ended = True
        self._publish_diagnostics()


def finish_node(node: Node) -> None:
    """End ``node`` as its process ends: its last diagnostics, then the flush to its readers.

    ``publish_final()``, where the node has one (its diagnostics saying ``ended``), then
    :func:`flush_publishers`; nothing once the context is down.  Used by :func:`run_node`
    and by the one-process runner for each of its nodes.
    """
    if not rclpy.ok():
        return
    final = getattr(node, 'publish_final', None)
    if final is not None:
        try:
            final()
        except Exception:       # ending regardless: the flush still runs
            pass
    flush_publishers(node)


def run_node(factory: Callable[[], Node], args=None,
             loop: Optional[Callable[[Node, object, threading.Event], None]] = None,
             executor_kind: Optional[str] = None) -> int:
    """Build the node with ``factory`` and spin it; the process exit status.

    A node may expose ``finished`` (an rclpy Future): the process then ends
    when it completes, with the node's ``exit_status`` if it has one (else 0).
    A node may expose ``publish_final()``: called once as it
    ends (after its spin, before :func:`flush_publishers`), for its last
    diagnostics, which say ``ended``, so a reader of the run (the bag) has its
    final counts.  ``loop(node, executor, stop)``, when given, replaces
    the spin.  SIGINT and SIGTERM set ``stop`` (rclpy's handlers are not
    installed, the context stays up), so the spin or the loop ends between two
    callbacks and the node can finish its work (the recorder drains its
    readers) before the process ends; once it has ended they are ignored
    (:func:`_ignore_stop_signals`): this is a process's main, not for use
    inside another program.  ``executor_kind`` is :func:`make_executor`'s
    ``kind``.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    interrupted = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: interrupted.set())
    node = None
    executor = None
    try:
        try:
            node = factory()
        except (StartupError, ParameterError) as exc:
            rclpy.logging.get_logger('triflex').fatal(f'cannot start: {exc}')
            return 2
        except Exception:
            if interrupted.is_set() or not rclpy.ok():     # stopped while being built
                return 0
            raise
        executor = make_executor(kind=executor_kind)
        executor.add_node(node)
        if loop is None:
            spin(executor, getattr(node, 'finished', None), stop=interrupted)
        else:
            loop(node, executor, interrupted)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None and getattr(node, 'exit_status', 0) == LINK_LOST:
            _leave_at_once(LINK_LOST)
        if node is not None:
            finish_node(node)
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        _ignore_stop_signals()
    return getattr(node, 'exit_status', 0) or 0


def _ignore_stop_signals() -> None:
    """Ignore SIGINT and SIGTERM from here on: the node has ended and the process is leaving.

    A second signal once the node has ended, before the interpreter is gone, would turn a
    clean end into death by that signal.  ``ros2 launch`` sends one: a Ctrl-C reaches the
    terminal's whole group, the monitor ends first, and the launch file, seeing the
    monitor's exit before launch's own shutdown, stops the others with SIGTERM while they
    end; with the default handlers put back they died with status -15 (2026-12-22,
    ``tests/test_ros2_launch.py``, on a machine whose interpreter teardown is slow).  What
    is left after this is the teardown itself; SIGKILL still ends a process stuck there.
    """
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)


def _leave_at_once(status: int) -> None:
    """End the process with ``status`` now, without tearing down its node or context.

    For a node whose link is gone (:data:`~triflex_core.csvlog.LINK_LOST`): nothing it would
    send on the way out can arrive, and Fast DDS 2.14.5 tearing down a TCP participant whose
    connection was cut and redials aborted the process (``terminate called after throwing an
    instance of 'std::system_error'`` in ``destroy_node``, 1 run of the rejoin test in 2 on
    2026-12-17), which ``scripts/node.sh`` cannot tell from a crash.  The kernel closes its
    sockets.
    """
    import sys
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(status)
