"""Running a triflex node as a process: ``main(args=None)`` of every node.

Follows the shape of ros2/demos ``demo_nodes_py``: init, build the node,
spin, and on Ctrl-C or an external shutdown (SIGTERM) destroy the node and
shut down.  A node refused at start-up (a bad parameter) logs why and the
process exits with status 2 instead of a traceback.

Ctrl-C (SIGINT) stops the spin loop between two callbacks rather than as a
``KeyboardInterrupt`` raised wherever the node happens to be: a callback
always runs to its end, so what it records (the monitor's CSV row and its
sample count, say) is never left half done.  SIGTERM keeps rclpy's own
handling (``ExternalShutdownException``), except for a node that brings its
own loop to :func:`run_node`.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Callable, Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

from triflex_agents.control import ParameterError
from triflex_agents.params import StartupError

__all__ = ['make_executor', 'spin', 'run_node']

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


def run_node(factory: Callable[[], Node], args=None,
             loop: Optional[Callable[[Node, object, threading.Event], None]] = None,
             executor_kind: Optional[str] = None) -> int:
    """Build the node with ``factory`` and spin it; the process exit status.

    A node may expose ``finished`` (an rclpy Future): the process then ends
    when it completes.  ``loop(node, executor, stop)``, when given, replaces
    the spin; SIGTERM then sets ``stop`` as SIGINT does, rclpy's handler is
    not installed and the context stays up, so the loop can finish its work
    (the recorder drains its readers) before it returns.  ``executor_kind``
    is :func:`make_executor`'s ``kind``.
    """
    own_term = loop is not None
    handlers = SignalHandlerOptions.NO if own_term else SignalHandlerOptions.SIGTERM
    rclpy.init(args=args, signal_handler_options=handlers)
    interrupted = threading.Event()
    previous = {s: signal.signal(s, lambda *_: interrupted.set())
                for s in ((signal.SIGINT, signal.SIGTERM) if own_term else (signal.SIGINT,))}
    node = None
    executor = None
    try:
        try:
            node = factory()
        except (StartupError, ParameterError) as exc:
            rclpy.logging.get_logger('triflex').fatal(f'cannot start: {exc}')
            return 2
        except Exception:
            if not rclpy.ok():      # SIGTERM while the node was being built: a clean stop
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
        if executor is not None:
            executor.shutdown(timeout_sec=1.0)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        for s, h in previous.items():
            signal.signal(s, h)
    return 0
