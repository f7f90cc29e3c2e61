"""The monitor: formation errors and inter-angle from ground truth, to a CSV.

Subscribes to ``ground_truth`` (geometry_msgs/PoseArray from the simulator)
and for every sample computes, for the paper's three agents (laws flexible, biased,
triangle), e1, e2, the third side and its error, the signed inter-angle from z1 to z2
and the formation's speed; for a formation of ``agents`` agents on a ``topology`` under
another law, an error per link, the angle at each agent that joins two links, the shape
error against the desired shape of ``vertices`` and against its mirror image, and the
speed (triflex_core.metrics; CSV columns :attr:`Target.columns
<triflex_core.metrics.Target.columns>`).  Such a run has converged when the shape error
stays within ``tolerance_m`` and the speed settles; the summary's ``outcome`` says where
it ended: the desired shape, its mirror image, or neither.  It publishes them on ``metrics``
(sensor_msgs/JointState, one named channel per metric), appends a row to
``<output_dir>/metrics.csv`` (one write per row; a new numbered file if one
exists already), logs progress every ``log_period`` simulated seconds and,
when the run has converged or ``max_time`` has passed, logs a summary and
writes ``summary.json`` beside the CSV.

Output that cannot be written (triflex_core.csvlog).  An ``output_dir`` that
cannot be created or written is refused at start-up (exit status 2, like a
refused parameter).  While the CSV grows, 16 KiB stay allocated beside it
(``.<csv name>.reserve``, removed when the monitor ends) for the summary and
the last log lines.  When a row cannot be written (the device is full, a
file size limit, read-only, I/O error) the monitor cuts the CSV back to its
last whole row, logs one error naming the file and the OS error, stops
writing, frees the reserve, writes the summary with ``output_error`` (or logs
that it could not) and ends its process with status 3
(:data:`triflex_core.csvlog.OUTPUT_FAILED`), whatever ``exit_on_done`` says.
A summary that cannot be written ends the process with status 3 too.

It also listens to ``diagnostics`` (diagnostic_msgs/DiagnosticArray): the
newest status of each node it heard (the simulator's counters, the agents')
goes into the summary under ``diagnostics``, by node name, and the
simulator's lockstep timeouts under ``lockstep_timeouts``.

Ground truth is for the simulator and the monitor only: no agent reads it.
"""

from __future__ import annotations

import json
import math
import os
import time
from typing import Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.clock import Clock, ClockType
from rclpy.task import Future
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from triflex_ros.interface import (DIAGNOSTICS, DIAGNOSTICS_QOS, GROUND_TRUTH, METRICS,
                                   LATCHED_QOS, METRICS_QOS, MONITOR, RECORDER,
                                   RECORDER_MATCHED, TRUTH_QOS, WORLD_FRAME,
                                   first_step_topics)
from triflex_ros import cdr
from triflex_ros.messages import stamp_to_ns
from triflex_ros.params import CheckedNode, StartupError, declare
from triflex_ros.runner import run_node
from triflex_core.csvlog import (OUTPUT_FAILED, RESERVE_BYTES, START_LIMIT, LineFile, Reserve,
                                 numbered_files, write_whole)
from triflex_core import laws
from triflex_core.control import ParameterError
from triflex_core.metrics import (COLUMNS, METRIC_NAMES, ConvergenceTracker, formation_metrics,
                                  formation_metrics_n, heading_deg, target_of, third_side)
from triflex_core.specs.simulator import MONITOR_SPECS

__all__ = ['MonitorNode', 'main']

NAN = float('nan')


class MonitorNode(CheckedNode):
    """The monitor; see the module docstring.

    Attributes
    ----------
    samples : int
        Ground-truth samples used.
    last : dict
        The latest metrics, with ``t``.
    summary : dict or None
        The summary, once the run has ended.
    done : rclpy.task.Future
        Done (with the summary) when the run has ended.
    finished : rclpy.task.Future
        Done when the process should end: with the run if ``exit_on_done``, and
        whenever the output could not be written.
    output_error : dict or None
        What could not be written (``file``, ``error``, ``errno``, ``message``),
        once something could not; also in the summary.
    diagnostics : dict
        Node name (relative to this node's namespace) -> its newest diagnostic values,
        key -> value string.
    """

    def __init__(self, node_name: str = MONITOR, **kwargs):
        super().__init__(node_name, **kwargs)
        v = declare(self, MONITOR_SPECS)       # every one read-only: they belong to the run
        self.params = v
        self._read_formation(v)
        self.samples = 0
        self.out_of_order = 0
        self.gaps = []              # samples that never came: {'after_t', 'before_t', 'missing'}
        self._step_ns = None        # the smallest stamp step seen: the simulator's dt
        self.last = {}
        self.last_positions = None
        self.headings = v['headings']
        self.last_headings = None
        self.summary: Optional[dict] = None
        self.done = Future()
        # The process ends with the run unless asked to keep publishing, and
        # always when its output cannot be written.
        self.finished = Future()
        #: The process's exit status beside OUTPUT_FAILED: START_LIMIT when no ground truth
        #: came within ``start_timeout``.
        self.exit_status = 0
        self.output_error: Optional[dict] = None
        self._prev = None  # (t, centroid) of the previous sample
        self._wall_first = self._wall_last = None
        self._next_log = 0.0

        self.csv_path = None
        self._csv: Optional[LineFile] = None
        self._reserve: Optional[Reserve] = None
        if v['output_dir']:
            self._open_output(v['output_dir'])
        self._pub = self.create_publisher(JointState, METRICS, METRICS_QOS)
        self._metrics_writer = cdr.JointStateWriter(WORLD_FRAME, self.names, len(self.names))
        self._take_truth(v)
        self.diagnostics = {}
        self._diag_sub = self.create_subscription(DiagnosticArray, DIAGNOSTICS,
                                                  self._on_diagnostics, DIAGNOSTICS_QOS)
        self.get_logger().info(
            (f'monitor up: d1={self.d1:g} m d2={self.d2:g} m d3*={self.d3_target:g} m'
             if self.paper else
             f'monitor up: {self.graph.n} agents on a {self.graph.topology}, law '
             f'{v["law"]}, desired side lengths '
             + ' '.join(f'{d:.4g}' for d in self.target.distances) + ' m')
            + (f', writing {self.csv_path}' if self.csv_path else ''))

    def _take_truth(self, v) -> None:
        """Subscribe to ground truth now, or once the recorder has matched (``wait_for_recorder``).

        And arm the start limit (``start_timeout``) on a steady clock.
        """
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._sub = None
        self._recorder_wait = None
        if v['wait_for_recorder']:
            # The simulator starts once the monitor reads ground truth: a recorder that has
            # not yet matched the formation's publishers and metrics would miss their first
            # messages.  So the recorder may start with the formation, not before it.
            self._recorder_wants = self._recorded_topics()
            self.get_logger().info('waiting for the recorder to read metrics and the '
                                   "formation's topics")
            self._recorded = set()
            self._recorder_sub = self.create_subscription(
                String, RECORDER_MATCHED, self._on_recorder_matched, LATCHED_QOS)
            self._recorder_wait = self.create_timer(0.05, self._subscribe_once_recorded,
                                                    clock=steady)
        else:
            self._subscribe_truth()
        self._start_timer = None
        if v['start_timeout'] > 0:
            self._start_timer = self.create_timer(v['start_timeout'], self._start_limit,
                                                  clock=steady)

    def _read_formation(self, v) -> None:
        """Read the graph and what the formation should reach: the metrics and their band."""
        try:
            self.graph = laws.graph_of(v)
            self.paper = v['law'] in laws.PAPER_LAWS
            if self.paper and self.graph != laws.PaperController.graph:
                raise ParameterError(f"law {v['law']!r} is the paper's three agents on a "
                                     f'chain, not {self.graph.n} on a {self.graph.topology}')
            self.target = None if self.paper else target_of(self.graph, laws.desired_shape(v))
        except ParameterError as exc:
            raise StartupError(str(exc)) from None
        self.d1, self.d2 = v['d1'], v['d2']
        self.d3_target = (third_side(self.d1, self.d2, v['target_angle_deg'])
                          if math.isfinite(v['target_angle_deg']) else NAN)
        if self.paper:
            self.names, columns = METRIC_NAMES, COLUMNS
            tolerances = {'e1': v['tolerance_m'], 'e2': v['tolerance_m'],
                          'angle_deg': v['tolerance_angle_deg'], 'speed': v['tolerance_speed']}
            self.expected = {'e1': v['expect_e1'], 'e2': v['expect_e2'],
                             'angle_deg': v['expect_angle_deg'], 'speed': v['expect_speed']}
        else:
            self.names, columns = self.target.names, self.target.columns
            tolerances = {'shape_error': v['tolerance_m'], 'speed': v['tolerance_speed']}
            self.expected = {'shape_error': 0.0, 'speed': v['expect_speed']}
        self.columns = columns + (tuple(f'psi{j}_deg' for j in self.graph.agents)
                                  if v['headings'] else ())
        self.tracker = ConvergenceTracker(tolerances, self.expected, v['hold_time'])

    def _metrics(self, xy, speed) -> dict:
        """Return the metrics of one sample of positions ``xy`` (m) and ``speed`` (m/s)."""
        if self.paper:
            return formation_metrics(xy, self.d1, self.d2, self.d3_target, speed)
        return formation_metrics_n(xy, self.target, speed)

    def _subscribe_truth(self) -> None:
        # Taken as its CDR bytes (triflex_ros.cdr): no message object per sample.
        self._sub = self.create_subscription(PoseArray, GROUND_TRUTH, self._on_truth, TRUTH_QOS,
                                             raw=True)

    def _recorded_topics(self) -> set:
        """Return the topics the recorder must have matched before the first step.

        Metrics and :func:`~triflex_ros.interface.first_step_topics` (as this node's
        namespace resolves them).
        """
        return {self._pub.topic_name} | {self.resolve_topic_name(t)
                                         for t in first_step_topics(self.graph.agents)}

    def _start_limit(self) -> None:
        """``start_timeout`` has passed: without a sample, say what is missing and end (4)."""
        self._start_timer.cancel()
        if self.samples or self.finished.done():
            return
        if self._sub is None:
            why = ('the recorder has not listed ' + ', '.join(
                sorted(self._recorder_wants - self._recorded)) + ' as matched')
        elif self.count_publishers(GROUND_TRUTH) == 0:
            why = 'no simulator publishes ground_truth'
        else:
            why = ('the simulator publishes ground_truth but has not started (its log names '
                   'who it waits for)')
        self.exit_status = START_LIMIT
        self.get_logger().error(
            f"start_timeout of {self.params['start_timeout']:g} s passed without ground truth: "
            f'{why} (exit status {START_LIMIT})')
        self.finished.set_result(None)

    def _on_recorder_matched(self, msg) -> None:
        self._recorded = set(msg.data.splitlines())

    def _subscribe_once_recorded(self) -> None:
        # Both ends matched: the recorder's readers list metrics and the formation's topics
        # (a reader drops data from a writer it has not matched yet) and this writer sees
        # the recorder's reader.
        if self._sub is not None or not self._recorder_wants <= self._recorded:
            return
        if self._pub.get_subscription_count() == 0 or not any(
                info.node_name == RECORDER
                for info in self.get_subscriptions_info_by_topic(self._pub.topic_name)):
            return
        # cancelled, not destroyed: an event the executor has queued for a destroyed entity
        # raises InvalidHandle out of spin_once (the recorder met it)
        self._recorder_wait.cancel()
        self._subscribe_truth()
        self.get_logger().info("the recorder reads metrics and the formation's topics: "
                               'reading ground truth')

    def _open_output(self, folder: str) -> None:
        """Create the CSV (with its header) and the reserve, or refuse the folder."""
        try:
            self._csv = LineFile.create_numbered(folder, 'metrics',
                                                 header=','.join(self.columns))
            self.csv_path = self._csv.path
            name = os.path.basename(self.csv_path)
            self._reserve = Reserve(os.path.join(folder, f'.{name}.reserve'), RESERVE_BYTES)
        except OSError as exc:
            if self._csv is not None:       # the header fitted, the reserve did not
                self._csv.close()
                try:
                    os.unlink(self.csv_path)
                except OSError:
                    pass
            raise StartupError(f'output_dir {folder!r} cannot be created or written: {exc}'
                               + (f' (with {RESERVE_BYTES // 1024} KiB kept for the summary)'
                                  if self._csv is not None else '')) from None

    def _output_failed(self, path: str, exc: OSError, detail: str) -> None:
        """Record and log that ``path`` could not be written, once the reserve is freed."""
        if self._reserve is not None:
            self._reserve.release()         # room for this log line and the summary
        name = os.path.basename(path)
        message = f'could not write {name}: {exc} ({detail})'
        self.get_logger().error(message)
        if self.output_error is None:
            self.output_error = {'file': path, 'error': str(exc), 'errno': exc.errno,
                                 'message': message}

    def _on_truth(self, msg: PoseArray) -> None:
        try:
            self._handle(msg)
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'ground truth sample not used: {exc!r}',
                                    throttle_duration_sec=5.0)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        try:
            prefix = self.get_namespace().rstrip('/') + '/'
            for status in msg.status:
                name = status.name
                name = name[len(prefix):] if name.startswith(prefix) else name
                self.diagnostics[name] = {kv.key: kv.value for kv in status.values}
        except Exception as exc:  # never raise out of a callback
            self.get_logger().error(f'diagnostics not used: {exc!r}', throttle_duration_sec=5.0)

    def lockstep_timeouts(self) -> int:
        """Lockstep timeouts the simulator has reported (0 if none)."""
        total = 0
        for values in self.diagnostics.values():
            try:
                total += int(values.get('lockstep timeouts', 0))
            except ValueError:
                pass
        return total

    def _handle(self, msg: PoseArray) -> None:
        """Use one sample: its metrics, CSV row, publication, progress line and verdict.

        The per-sample path, so most of its steps stay inline; the rare ones are methods.
        """
        if self.summary is not None:
            return
        n = self.graph.n
        t_ns, poses = _poses_of(msg)
        if len(poses) != n:
            raise ValueError(f'ground truth has {len(poses)} poses, expected {n}')
        t = t_ns * 1e-9
        if self._prev is not None and t_ns <= self._prev[0]:
            self.out_of_order += 1
            return
        if self._prev is not None:
            self._note_gap(self._prev[0], t_ns)
        xy = [(p[0], p[1]) for p in poses]
        cx, cy = _centroid(xy)
        speed = NAN
        if self._prev is not None:
            dt = (t_ns - self._prev[0]) * 1e-9
            speed = math.hypot(cx - self._prev[1], cy - self._prev[2]) / dt
        self._prev = (t_ns, cx, cy)
        m = self._metrics(xy, speed)
        values = [m[k] for k in self.names]
        psi = [heading_deg(p[5], p[6]) for p in poses] if self.headings else []
        # The sample is recorded (CSV row, count, latest values) before it is
        # published: a publish that fails while the process shuts down must
        # not leave a sample counted in the summary but missing from the CSV.
        if self._csv is not None:
            row = (t, *(c for p in xy for c in p), *values, *psi)
            # One write per row, straight to the file: a row is on disk (and whole)
            # before the next sample is handled; a row that does not fit is undone.
            try:
                self._csv.write_line(','.join(map(repr, row)))
            except OSError as exc:
                self._row_failed(exc)
                return
        self.samples += 1
        self._wall_last = time.monotonic()
        if self._wall_first is None:
            self._wall_first = self._wall_last
        self.last = dict(m, t=t)
        self.last_positions = xy
        if self.headings:
            self.last_headings = psi

        if self._pub.get_subscription_count() > 0:     # nobody listening: skip the serialisation
            self._pub.publish(self._metrics_writer.write(
                t_ns // 1_000_000_000, t_ns % 1_000_000_000, values))

        if self.params['log_period'] > 0 and t >= self._next_log:
            self._log_progress(t, m)
        converged = self.tracker.update(t, m) if math.isfinite(speed) else False
        if converged or t >= self.params['max_time']:
            self._finish(converged, t)

    # The two off the per-sample path: a row that could not be written, a progress line.
    def _row_failed(self, exc: OSError) -> None:
        """Log that the CSV row could not be written and end the run (as not converged)."""
        self._output_failed(
            self.csv_path, exc,
            f'in {os.path.dirname(self.csv_path)}; the {self.samples} rows before it '
            + ('are whole' if self._csv.intact else 'are kept, the last may be cut')
            + '; stopping the run')
        self._finish(False, self.last.get('t', NAN))

    def _log_progress(self, t: float, m: dict) -> None:
        """Log the metrics ``m`` at ``t``; the next line is due ``log_period`` later."""
        self._next_log = t + self.params['log_period']
        if not self.paper:
            worst = max(abs(m[f'e{k}']) for k in range(1, len(self.target.links) + 1))
            self.get_logger().info(
                f't={t:8.2f} s  shape error={m["shape_error"]:.4f} m  (mirror '
                f'{m["mirror_error"]:.4f} m)  max |e_k|={worst:.4f} m  speed={m["speed"]:.4f} m/s')
            return
        self.get_logger().info(
            f't={t:8.2f} s  e1={m["e1"]:+.4f} m  e2={m["e2"]:+.4f} m  '
            f'angle={m["angle_deg"]:+8.3f} deg  speed={m["speed"]:.4f} m/s')

    def _note_gap(self, prev_ns: int, t_ns: int) -> None:
        """Record the samples missing between two stamps, if any.

        Steps are of dt, learnt as the smallest step seen: a gap before the first step of dt
        goes unnoticed.
        """
        step = t_ns - prev_ns
        if self._step_ns is None or step < self._step_ns:
            self._step_ns = step
            return
        missing = round(step / self._step_ns) - 1
        if missing > 0:
            self.gaps.append({'after_t': prev_ns * 1e-9, 'before_t': t_ns * 1e-9,
                              'missing': missing})
            self.get_logger().warning(
                f'{missing} ground-truth samples never came between t={prev_ns * 1e-9:.3f} s '
                f'and t={t_ns * 1e-9:.3f} s: the CSV has a gap there (summary: gaps)')

    def _finish(self, converged: bool, t: float, interrupted: bool = False) -> None:
        since = self.tracker.in_band_since if any(
            math.isfinite(x) for x in self.expected.values()) else self.tracker.settled_since
        self.summary = {
            'scenario': self.params['scenario'],
            'shape_check': self.params['shape_check'] or None,
            'converged': bool(converged),
            'interrupted': interrupted,
            't_end': t,
            'settling_time': since if (converged and since is not None) else None,
            'samples': self.samples,
            'wall_s': ((self._wall_last - self._wall_first)
                       if self._wall_first is not None else None),
            'out_of_order': self.out_of_order,
            'missing_samples': sum(g['missing'] for g in self.gaps),
            'gaps': self.gaps,
            'agents': self.graph.n,
            'topology': self.graph.topology,
            **({} if self.paper else {'law': self.params['law'],
                                      'outcome': self._outcome()}),
            'final': {k: self.last.get(k, NAN) for k in self.names},
            'final_positions': self.last_positions,
            **({'final_headings_deg': self.last_headings} if self.headings else {}),
            'expected': {k: x for k, x in self.expected.items() if math.isfinite(x)},
            'csv': self.csv_path,
            'csv_files': ((numbered_files(os.path.dirname(self.csv_path), 'metrics')
                           or [self.csv_path]) if self.csv_path else []),
            'output_error': self.output_error,
            'lockstep_timeouts': self.lockstep_timeouts(),
            'diagnostics': {name: dict(v) for name, v in sorted(self.diagnostics.items())},
        }
        verdict = (f'converged within tolerance at t={since:.2f} s '
                   f'(held {self.params["hold_time"]:g} s)'
                   if converged else
                   f'NOT converged by t={t:.2f} s' + (' (interrupted)' if interrupted else '')
                   + (' (output failed)' if self.output_error else ''))
        f = self.summary['final']
        timeouts = self.summary['lockstep_timeouts']
        final = (f'final e1={f["e1"]:+.6f} m e2={f["e2"]:+.6f} m d3={f["d3"]:.6f} m '
                 f'angle={f["angle_deg"]:+.4f} deg speed={f["speed"]:.6f} m/s' if self.paper else
                 f'{self.summary["outcome"]}: final shape error {f["shape_error"]:.6f} m '
                 f'(mirror image {f["mirror_error"]:.6f} m) speed={f["speed"]:.6f} m/s')
        self.get_logger().info(
            f'summary: {verdict}; {final}; '
            f'{self.samples} samples' + (f'; CSV {self.csv_path}' if self.csv_path else '')
            + (f'; {timeouts} lockstep timeouts' if timeouts else ''))
        if self.csv_path is not None:
            self._write_summary()
        if not self.done.done():
            self.done.set_result(self.summary)
        if (self.params['exit_on_done'] or self.output_error) and not self.finished.done():
            self.finished.set_result(self.summary)

    def _outcome(self) -> str:
        """Say where an n-agent formation ended: its desired shape, the mirror image, neither."""
        tol = self.params['tolerance_m']
        if not self.last:
            return 'no sample'
        if self.last['shape_error'] <= tol:
            return 'the desired shape'
        if self.last['mirror_error'] <= tol:
            return 'the mirror image of the desired shape'
        return 'neither the desired shape nor its mirror image'

    def _write_summary(self) -> None:
        """Write summary.json beside the CSV, in the reserve's room; log if it cannot."""
        if self._reserve is not None:
            self._reserve.release()
        path = os.path.join(os.path.dirname(self.csv_path), 'summary.json')
        try:
            write_whole(path, json.dumps(self.summary, indent=2, allow_nan=True) + '\n')
        except OSError as exc:
            self._output_failed(path, exc, 'the summary is in this log only')
            self.summary['output_error'] = self.output_error

    def destroy_node(self):
        try:
            if self.summary is None and self.samples > 0:
                self._finish(False, self.last['t'], interrupted=True)   # stopped before the end
        finally:
            if self._csv is not None:
                self._csv.close()
            if self._reserve is not None:
                self._reserve.release()
        return super().destroy_node()


def _poses_of(msg) -> Tuple[int, list]:
    """Return the stamp (ns) and the poses ``(x, y, z, qx, qy, qz, qw)`` of a ground truth.

    ``msg`` is its CDR bytes (as the monitor takes it) or a ``PoseArray``.
    """
    if isinstance(msg, bytes):
        (sec, nanosec), _, poses = cdr.read_pose_array(msg)
        return sec * 1_000_000_000 + nanosec, poses
    return stamp_to_ns(msg.header.stamp), [
        (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
         p.orientation.z, p.orientation.w) for p in msg.poses]


def _centroid(xy) -> Tuple[float, float]:
    """Return the mean of the points ``xy`` (m); three summed in order, more with fsum."""
    n = len(xy)
    if n == 3:          # the paper's triangle: the sums the recorded CSVs were written with
        return ((xy[0][0] + xy[1][0] + xy[2][0]) / 3.0, (xy[0][1] + xy[1][1] + xy[2][1]) / 3.0)
    return math.fsum(p[0] for p in xy) / n, math.fsum(p[1] for p in xy) / n


def main(args=None):
    """Run the monitor; status 3 if its output could not be written (else run_node's)."""
    made = []

    def build():
        made.append(MonitorNode())
        return made[-1]

    status = run_node(build, args=args)
    if status == 0 and made and made[0].output_error is not None:
        return OUTPUT_FAILED
    return status


if __name__ == '__main__':
    raise SystemExit(main())
