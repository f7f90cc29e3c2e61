"""rosbag2 bags with MCAP storage, written and read with ``rosbags``: no ROS here.

The recorder node (:mod:`triflex_sim.nodes.recorder_node`) hands every message it receives, still
serialized (CDR, as it came off the wire), to a :class:`BagWriter`, which writes it unchanged
into ``<folder>/<folder name>.mcap`` with its receive time, and at :meth:`BagWriter.close`
writes ``metadata.yaml`` the way ``ros2 bag record`` of ROS 2 Jazzy does:

* metadata **version 9**, what Jazzy's rosbag2 writes (``BagMetadata::version`` in
  rosbag2_storage's ``bag_metadata.hpp`` on the jazzy branch; Jazzy's reader takes every
  version from 1 to 9).  From version 9 on, each topic's ``offered_qos_profiles`` is a YAML
  list of profiles with policy names (``reliable``, ``volatile``...); up to version 8 it
  was one YAML string with the policies as numbers (and the MCAP channel's own
  ``offered_qos_profiles`` metadata still is a string, in Jazzy too);
* each topic's Jazzy type name (``geometry_msgs/msg/PoseArray``), ``serialization_format:
  cdr``, the QoS its publishers offered when its first message came (as discovery reports
  them: history ``unknown``, depth 0, the rest as set; the same in the MCAP channel) and its
  ``type_description_hash`` (RIHS01, the publisher's);
* ``ros_distro: jazzy``, ``storage_identifier: mcap``.

Readers: :func:`read_messages` (raw), :func:`ground_truth` (decoded poses), :func:`bag_columns`
(the same columns as the monitor's CSV, for the plots) and :func:`bag_info`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Dict, Iterable, Iterator, List, Mapping, Optional, Sequence, Tuple

__all__ = ['BAG_VERSION', 'ROS_DISTRO', 'BAG_STEM', 'INFINITE_NS', 'qos_profile',
           'BagWriter', 'bag_folder', 'is_bag', 'read_messages', 'ground_truth', 'bag_columns',
           'bag_info', 'stamps', 'Scan', 'scan', 'holes', 'final_reports', 'unrecorded']

#: rosbag2 metadata version written: Jazzy's own (see the module docstring).
BAG_VERSION = 9
#: The ROS distribution the bag's messages come from (``ros_distro`` in metadata.yaml).
ROS_DISTRO = 'jazzy'
#: Name of a run's bag folder in its run folder (``bag``, then ``bag-1``...).
BAG_STEM = 'bag'
#: An infinite QoS duration, ns (``RMW_DURATION_INFINITE``: 9223372036 s 854775807 ns).
INFINITE_NS = 2**63 - 1

_PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16',
               'uint16', 'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}


def qos_profile(history: int, depth: int, reliability: int, durability: int,
                deadline_ns: int = INFINITE_NS, lifespan_ns: int = INFINITE_NS,
                liveliness: int = 1, lease_ns: int = INFINITE_NS,
                avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile as plain data (the rmw policy numbers, durations in ns).

    The numbers are rmw's: history 0 system default, 1 keep last, 2 keep all, 3 unknown;
    reliability 1 reliable, 2 best effort; durability 1 transient local, 2 volatile;
    liveliness 1 automatic, 3 manual by topic.
    """
    return {'history': int(history), 'depth': int(depth), 'reliability': int(reliability),
            'durability': int(durability), 'deadline_ns': int(deadline_ns),
            'lifespan_ns': int(lifespan_ns), 'liveliness': int(liveliness),
            'lease_ns': int(lease_ns),
            'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions)}


def _rosbags_qos(p: Mapping):
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    def time(ns):
        ns = min(int(ns), INFINITE_NS)
        return QosTime(ns // 10**9, ns % 10**9)
    return Qos(QosHistory(p['history']), p['depth'], QosReliability(p['reliability']),
               QosDurability(p['durability']), time(p['deadline_ns']), time(p['lifespan_ns']),
               QosLiveliness(p['liveliness']), time(p['lease_ns']),
               p['avoid_ros_namespace_conventions'])


def typestore():
    """Return the rosbags type store of ROS 2 Jazzy's message types."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _msg_file(msgtype: str, prefixes: Iterable[str]) -> Optional[Path]:
    pkg, _, name = msgtype.split('/')
    for prefix in prefixes:
        path = Path(prefix) / 'share' / pkg / 'msg' / f'{name}.msg'
        if path.is_file():
            return path
    return None


def _register(store, msgtype: str, prefixes: List[str], seen=None) -> None:
    """Register ``msgtype`` and the types it uses from the ``.msg`` files under ``prefixes``.

    The files are ``share/<pkg>/msg/<Name>.msg``, as an ament install has them; KeyError if
    one is not found.
    """
    from rosbags.typesys import get_types_from_msg
    seen = set() if seen is None else seen
    if msgtype in store.types or msgtype in seen:
        return
    seen.add(msgtype)
    path = _msg_file(msgtype, prefixes)
    if path is None:
        raise KeyError(f'no definition of {msgtype} in the typestore or under {prefixes}')
    text = path.read_text(encoding='utf-8')
    pkg = msgtype.split('/')[0]
    for line in text.splitlines():
        tokens = line.split('#', 1)[0].split()
        if len(tokens) < 2:
            continue
        base = re.sub(r'(\[.*\]|<=\d+)$', '', tokens[0])
        if base in _PRIMITIVES or base == 'time' or base == 'duration':
            continue
        ref = base if '/' in base else f'{pkg}/{base}'
        if ref.count('/') == 1:
            ref = ref.replace('/', '/msg/')
        _register(store, ref, prefixes, seen)
    store.register(get_types_from_msg(text, msgtype))


class BagWriter:
    """A new rosbag2 bag (MCAP storage) taking messages as they were received.

    Parameters
    ----------
    path : str or Path
        The bag's folder; it must not exist (its parent is created if needed).
    prefixes : list of str, optional
        Where to look for ``share/<pkg>/msg/*.msg`` of a type the Jazzy typestore of
        ``rosbags`` lacks; default ``AMENT_PREFIX_PATH``.

    Attributes
    ----------
    path : Path
        The bag's folder.
    counts : dict
        Messages written per topic.
    skipped : dict
        Topic -> why its messages are not written (its type could not be resolved).
    """

    def __init__(self, path, prefixes: Optional[List[str]] = None):
        from rosbags.rosbag2 import StoragePlugin, Writer
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._store = typestore()
        self._prefixes = (prefixes if prefixes is not None else
                          [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                           if p])
        self._conns: Dict[str, object] = {}
        self._offers: Dict[str, Dict[object, dict]] = {}
        self._hashes: Dict[str, str] = {}
        self.counts: Dict[str, int] = {}
        self.skipped: Dict[str, str] = {}
        self.closed = False

    def offer(self, topic: str, offers: Mapping[object, Mapping], type_hash: str = '') -> None:
        """Note the QoS profiles the publishers of ``topic`` offer and its type hash.

        ``offers`` maps publisher id -> profile (:func:`qos_profile`), the type hash is
        ``RIHS01_...``: those noted before the topic's first message are its QoS in the bag.
        """
        self._offers.setdefault(topic, {}).update({k: dict(v) for k, v in offers.items()})
        if type_hash and type_hash.startswith('RIHS01_'):
            self._hashes.setdefault(topic, type_hash)

    def _connection(self, topic: str, msgtype: str):
        conn = self._conns.get(topic)
        if conn is not None or topic in self.skipped:
            return conn
        try:
            if msgtype not in self._store.types:
                _register(self._store, msgtype, self._prefixes)
            msgdef, _ = self._store.generate_msgdef(msgtype, ros_version=2)
            rihs01 = self._hashes.get(topic) or self._store.hash_rihs01(msgtype)
        except Exception as exc:        # a type we cannot describe: skip the topic, say why
            self.skipped[topic] = f'{msgtype}: {exc}'
            return None
        conn = self._writer.add_connection(
            topic, msgtype, msgdef=msgdef, rihs01=rihs01,
            offered_qos_profiles=[_rosbags_qos(p) for p in self._offers.get(topic, {}).values()])
        self._conns[topic] = conn
        self.counts[topic] = 0
        return conn

    def write(self, topic: str, msgtype: str, t_ns: int, data) -> bool:
        """Write one serialized message received at ``t_ns`` (ns since the epoch).

        Return False if the topic is skipped (:attr:`skipped`).
        """
        conn = self._connection(topic, msgtype)
        if conn is None:
            return False
        self._writer.write(conn, int(t_ns), data)
        self.counts[topic] += 1
        return True

    def close(self) -> dict:
        """Write the rest of the MCAP file and ``metadata.yaml``; :func:`bag_info` of the bag.

        Each topic's offered QoS in the metadata is the one its MCAP channel got with its
        first message (the publishers known then), as ``ros2 bag record`` writes it: the two
        must be equal, for readers (``rosbags`` among them) match a channel to its
        metadata entry by them, and skip the messages of a channel that differs.  Closing
        again does nothing.
        """
        if self.closed:
            return bag_info(self.path)
        self.closed = True
        self._writer.close()
        meta = self.path / 'metadata.yaml'
        text = meta.read_text(encoding='utf-8')
        fixed = re.sub(r'(?m)^(\s*ros_distro:) rosbags$', rf'\1 {ROS_DISTRO}', text)
        tmp = meta.with_suffix('.yaml.tmp')
        tmp.write_text(fixed, encoding='utf-8')
        os.replace(tmp, meta)
        return bag_info(self.path)


def bag_folder(folder, n: int = 0) -> Path:
    """Return the ``n``-th bag folder name in ``folder``: ``bag``, then ``bag-<n>``."""
    return Path(folder) / (BAG_STEM if n == 0 else f'{BAG_STEM}-{n}')


def is_bag(path) -> bool:
    """Whether ``path`` is a rosbag2 bag folder (holds ``metadata.yaml``)."""
    return (Path(path) / 'metadata.yaml').is_file()


def _bag_dir(path) -> Path:
    path = Path(path)
    if path.is_file() and path.suffix == '.mcap' and is_bag(path.parent):
        return path.parent
    return path


def read_messages(path, topics: Optional[Iterable[str]] = None
                  ) -> Iterator[Tuple[str, str, int, bytes]]:
    """Yield ``(topic, type, receive time ns, serialized data)`` of every message of a bag.

    The bag is at ``path`` (its folder or its ``.mcap`` file); messages come in receive-time
    order, only those of ``topics`` if given.
    """
    from rosbags.rosbag2 import Reader
    with Reader(_bag_dir(path)) as reader:
        want = None if topics is None else set(topics)
        conns = [c for c in reader.connections if want is None or c.topic in want]
        for conn, t_ns, data in reader.messages(connections=conns):
            yield conn.topic, conn.msgtype, t_ns, bytes(data)


def _topic(path, suffix: str, namespace: str = '') -> Optional[str]:
    want = f"{namespace.rstrip('/')}/{suffix}"
    names = [t for t in bag_info(path)['topics'] if t == want or t.endswith(f'/{suffix}')]
    return want if want in names else (names[0] if names else None)


def ground_truth(path, namespace: str = '') -> List[Tuple[int, List[Tuple[float, float]], int]]:
    """Return the ground-truth samples of the bag, in the order received.

    Each is ``(stamp ns, [(x1, y1), .., (xn, yn)] in m, receive time ns)``, one position per
    agent of the formation.

    The topic is ``<namespace>/ground_truth`` (default: the bag's only or first one).
    """
    topic = _topic(path, 'ground_truth', namespace)
    if topic is None:
        return []
    store = typestore()
    out = []
    for _, msgtype, t_ns, data in read_messages(path, [topic]):
        msg = store.deserialize_cdr(data, msgtype)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        out.append((stamp, [(p.position.x, p.position.y) for p in msg.poses], t_ns))
    return out


def _bag_metrics(path, namespace: str) -> Tuple[Dict[int, Dict[str, float]], Tuple[str, ...]]:
    """Return the bag's ``metrics`` by stamp (ns), and the names its first message carries."""
    topic = _topic(path, 'metrics', namespace)
    metrics: Dict[int, Dict[str, float]] = {}
    names: Tuple[str, ...] = ()
    if topic is None:
        return metrics, names
    store = typestore()
    for _, msgtype, _, data in read_messages(path, [topic]):
        msg = store.deserialize_cdr(data, msgtype)
        stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        metrics[stamp] = dict(zip(msg.name, (float(v) for v in msg.position)))
        names = names or tuple(msg.name)
    return metrics, names


def _paper_metrics(path, d1: Optional[float], d2: Optional[float], missing: int):
    """Return ``metrics(xy, speed)`` of the paper's three agents against d1, d2 (m).

    The distances are the scenario's beside the bag unless both are given.
    """
    import math

    from triflex_core.metrics import formation_metrics, third_side
    if d1 is None or d2 is None:
        d1, d2, theta = _scenario_distances(_bag_dir(path).parent)
    else:
        theta = math.nan
    if d1 is None:
        raise ValueError(f'{path}: metrics of {missing} samples are not in the bag, '
                         'and no scenario.yaml beside it gives d1 and d2')
    d3 = third_side(d1, d2, theta) if math.isfinite(theta) else math.nan
    return lambda xy, speed: formation_metrics(xy, d1, d2, d3, speed)


def _formation_target(path, n: int, missing: int):
    """Return the Target of the ``n`` agents of the scenario beside the bag.

    Raises
    ------
    ValueError
        If no ``scenario.yaml`` beside the bag holds ``n`` agents to a shape.
    """
    from triflex_sim.io.runs import scenario_target
    target = scenario_target(_bag_dir(path).parent / 'scenario.yaml')
    if target is None or target.n != n:
        raise ValueError(f'{path}: metrics of {missing} samples are not in the bag, and no '
                         f'scenario.yaml beside it gives the desired shape of {n} agents')
    return target


def _is_paper(path, n: int, names: Sequence[str]) -> bool:
    """Tell whether the bag is of the paper's three agents (their metrics, else their law)."""
    if n != 3:
        return False
    if names:
        return 'angle_deg' in names
    from triflex_sim.io.runs import scenario_target
    return scenario_target(_bag_dir(path).parent / 'scenario.yaml') is None


def _layout(path, n: int, names: Sequence[str], d1: Optional[float], d2: Optional[float],
            missing: int):
    """Return the metric names, the columns and ``metrics(xy, speed)`` of the bag's rows.

    ``metrics`` is for the samples the bag has no metrics of (None when there are none).
    """
    from triflex_core.metrics import COLUMNS, METRIC_NAMES, formation_metrics_n, position_columns
    if _is_paper(path, n, names):
        return METRIC_NAMES, COLUMNS, (_paper_metrics(path, d1, d2, missing) if missing
                                       else None)
    columns = ('t',) + position_columns(n)
    if not missing:
        return tuple(names), columns + tuple(names), None
    target = _formation_target(path, n, missing)
    names = tuple(names or target.names)

    def compute(xy, speed):
        return formation_metrics_n(xy, target, speed)
    return names, columns + names, compute


def bag_columns(path, namespace: str = '', d1: Optional[float] = None,
                d2: Optional[float] = None) -> Dict[str, 'object']:
    """Return the monitor CSV's columns from a bag, in the layout the run's CSV has.

    The paper's three agents get :data:`triflex_core.metrics.COLUMNS`; ``n`` agents ``t``,
    their positions and the names of the bag's metrics messages (else those of the
    scenario's :class:`~triflex_core.metrics.Target`), as :func:`triflex_sim.io.runs.
    layout_of` reads them.  ``n`` is the number of poses of ground truth.  The columns are
    float arrays, one row per ground-truth sample (the first of a repeated stamp).

    Positions come from ``ground_truth``; the metrics from the ``metrics`` messages of the
    same stamp when the bag has them, else they are computed (:mod:`triflex_core.metrics`):
    the paper's with ``d1``, ``d2`` (m; default from ``scenario.yaml`` beside the bag's
    folder), any other formation's against the desired shape of that ``scenario.yaml``.

    Raises
    ------
    ValueError
        If metrics must be computed and the distances or the shape are not known.
    """
    import math

    import numpy as np

    samples, seen = [], set()
    for stamp, xy, _ in ground_truth(path, namespace):
        if stamp not in seen:
            seen.add(stamp)
            samples.append((stamp, xy))
    n = len(samples[0][1]) if samples else 3
    samples = [(stamp, xy) for stamp, xy in samples if len(xy) == n]
    metrics, names = _bag_metrics(path, namespace)
    missing = sum(1 for s, _ in samples if s not in metrics)
    names, columns, compute = _layout(path, n, names, d1, d2, missing)
    rows, prev = [], None
    for stamp, xy in samples:
        m = metrics.get(stamp)
        cx, cy = sum(p[0] for p in xy) / len(xy), sum(p[1] for p in xy) / len(xy)
        if m is None:
            speed = (math.hypot(cx - prev[1], cy - prev[2]) / ((stamp - prev[0]) * 1e-9)
                     if prev is not None else math.nan)
            m = compute(xy, speed)
        prev = (stamp, cx, cy)
        rows.append([stamp * 1e-9, *(c for p in xy for c in p),
                     *(m.get(k, math.nan) for k in names)])
    data = np.array(rows, dtype=float).reshape(-1, len(columns))
    return {name: data[:, k] for k, name in enumerate(columns)}


def _scenario_distances(folder: Path):
    """``(d1, d2, target angle deg)`` of the ``scenario.yaml`` in ``folder``, or Nones."""
    import math
    path = folder / 'scenario.yaml'
    if not path.is_file():
        return None, None, math.nan
    from triflex_core.scenario import node_parameters
    monitor = node_parameters(str(path), 'monitor')
    theta = monitor.get('target_angle_deg', math.nan)
    return monitor.get('d1'), monitor.get('d2'), theta


def bag_info(path) -> dict:
    """Return what ``metadata.yaml`` of the bag says.

    The keys are ``version``, ``storage``, ``ros_distro``, ``messages``, ``duration_s``,
    ``topics`` (name -> ``{'type', 'count', 'qos'}``), the ``files``, and ``bytes`` (the
    folder's size).
    """
    import yaml
    folder = _bag_dir(path)
    with open(folder / 'metadata.yaml', encoding='utf-8') as fh:
        info = yaml.safe_load(fh)['rosbag2_bagfile_information']
    topics = {t['topic_metadata']['name']: {'type': t['topic_metadata']['type'],
                                            'count': t['message_count'],
                                            'qos': t['topic_metadata']['offered_qos_profiles'],
                                            'hash': t['topic_metadata'].get(
                                                'type_description_hash', '')}
              for t in info['topics_with_message_count']}
    files = [folder / f for f in info.get('relative_file_paths', [])]
    return {'version': info['version'], 'storage': info['storage_identifier'],
            'ros_distro': info.get('ros_distro', ''), 'messages': info['message_count'],
            'duration_s': info['duration']['nanoseconds'] * 1e-9, 'topics': topics,
            'files': [str(f) for f in files],
            'bytes': sum(f.stat().st_size for f in folder.iterdir() if f.is_file())}


#: Topics (suffixes) whose messages carry a ``std_msgs/Header`` first: their stamp is at a
#: fixed place in the CDR bytes, read without decoding (:func:`stamps`).
STAMPED = ('ground_truth', 'metrics', 'range_bearing', 'cmd_vel')


def stamps(path) -> Dict[str, List[int]]:
    """Return the header stamps (ns) of the :data:`STAMPED` topics of the bag, per topic.

    They come in the order received, read from the CDR bytes: the 4-byte encapsulation
    header, then ``int32 sec``, ``uint32 nanosec`` (little or big endian as the first bytes
    say).
    """
    return scan(path).stamps


class Scan:
    """What the run's bag check reads of a bag, in one pass (:func:`scan`).

    Attributes
    ----------
    stamps : dict
        Topic -> the header stamps (ns) of its messages in the order received, for the
        :data:`STAMPED` topics.
    diagnostics : list
        ``(topic, type, data)`` of every ``diagnostics`` message, in the order received.
    """

    def __init__(self):
        self.stamps: Dict[str, List[int]] = {}
        self.diagnostics: List[Tuple[str, str, bytes]] = []


def scan(path) -> Scan:
    """Read the stamps and the diagnostics of a bag in one pass (see :class:`Scan`)."""
    import struct
    out = Scan()
    names = bag_info(path)['topics']
    stamped = {t for t in names if t.rsplit('/', 1)[-1] in STAMPED}
    diagnostics = {t for t in names if t.rsplit('/', 1)[-1] == 'diagnostics'}
    little, big = struct.Struct('<iI'), struct.Struct('>iI')
    for topic, msgtype, _, data in read_messages(path, stamped | diagnostics):
        if topic in diagnostics:
            out.diagnostics.append((topic, msgtype, data))
        elif len(data) >= 12:
            sec, nsec = (little if data[1] & 1 else big).unpack_from(data, 4)
            out.stamps.setdefault(topic, []).append(sec * 10**9 + nsec)
    return out


def holes(path, scanned: Optional[Scan] = None) -> Dict[str, int]:
    """Messages missing *inside* each stamped topic's recording, per topic (0: none).

    A step of a lockstep run is one ground-truth stamp, and every measurement, command and
    metrics message carries the stamp of its step.  So: ground truth lacks the steps between
    its first and last stamp that are not there (steps of its most common stamp spacing);
    another topic whose stamps are all ground-truth stamps lacks the ground-truth stamps
    from the first one to its own last that it has not (so a topic matched late, after
    the run started, shows its first steps missing).  Negative stamps (the agents'
    watchdog stops) are left out.  A topic that does not follow the steps (free mode's
    links, on their own timers) is not judged, nor messages lost after a topic's last
    recorded one.  ``scanned``: the bag's :func:`scan`, if already read.
    """
    from collections import Counter
    per = {t: [x for x in v if x >= 0]
           for t, v in (scanned or scan(path)).stamps.items()}
    truth = next((v for t, v in per.items() if t.endswith('/ground_truth')), None)
    if not truth:
        return {}
    steps = sorted(set(truth))
    out = {}
    spacing = Counter(b - a for a, b in zip(steps, steps[1:])).most_common(1)
    if spacing and spacing[0][0] > 0:
        dt = spacing[0][0]
        out[next(t for t in per if t.endswith('/ground_truth'))] = sum(
            max(0, round((b - a) / dt) - 1) for a, b in zip(steps, steps[1:]))
    known = set(steps)
    for topic, values in per.items():
        if topic.endswith('/ground_truth') or not values or not set(values) <= known:
            continue
        have, lo, hi = set(values), steps[0], max(values)
        out[topic] = sum(1 for x in steps if lo <= x <= hi and x not in have)
    return out


def final_reports(path, scanned: Optional[Scan] = None) -> Dict[str, Dict[str, int]]:
    """Return what each node says it sent, from its last diagnostics in the bag, if final.

    A simulator or an agent publishes one last ``diagnostics`` message as it ends (its
    message says ``ended``: :func:`triflex_ros.runner.run_node`).  From it: the
    simulator's ``sent ground truth`` and ``sent agent<i>`` (its ``ground_truth`` and
    ``agent<i>/range_bearing``), an agent's ``commands sent`` (its ``cmd_vel``), topics in
    the node's namespace.  Returns node name (fully qualified, as in the status) ->
    ``{topic: messages sent}``; a node whose last status in the bag is not final is left
    out, and so is one whose counts went down along the bag (a restarted process: the
    last one's counts are not the node's).  ``scanned``: the bag's :func:`scan`, if already
    read.
    """
    store = typestore()
    last: Dict[str, object] = {}
    restarted = set()
    for topic, msgtype, data in (scanned or scan(path)).diagnostics:
        for status in store.deserialize_cdr(data, msgtype).status:
            before = last.get(status.name)
            if before is not None and any(
                    _count(before, kv.key) > _count(status, kv.key) for kv in status.values):
                restarted.add(status.name)
            last[status.name] = status
    out: Dict[str, Dict[str, int]] = {}
    for name, status in last.items():
        if name in restarted or 'ended' not in status.message.split('; '):
            continue
        values = {kv.key: kv.value for kv in status.values}
        ns = name.rsplit('/', 1)[0]
        try:
            if 'sent ground truth' in values:
                sent = {f'{ns}/ground_truth': int(values['sent ground truth'])}
                sent.update({f'{ns}/{k[5:]}/range_bearing': int(v) for k, v in values.items()
                             if re.fullmatch(r'sent agent\d+', k)})
            elif 'commands sent' in values and re.fullmatch(r'agent\d+', status.hardware_id):
                sent = {f'{ns}/{status.hardware_id}/cmd_vel': int(values['commands sent'])}
            else:
                continue
        except ValueError:              # not a count: nothing to judge by
            continue
        out[name] = sent
    return out


def _count(status, key: str) -> int:
    for kv in status.values:
        if kv.key == key:
            try:
                return int(kv.value)
            except ValueError:
                return 0
    return 0


def unrecorded(path, reports: Optional[Mapping[str, Mapping[str, int]]] = None
               ) -> Dict[str, int]:
    """Messages the nodes sent that the bag lacks, per topic.

    Unlike :func:`holes` this covers the end of a recording too (messages lost after a
    topic's last recorded one), for the topics of the nodes that left a final report
    (``reports``: :func:`final_reports` of the bag, read here if not given).
    """
    counts = {t: i['count'] for t, i in bag_info(path)['topics'].items()}
    reports = final_reports(path) if reports is None else reports
    return {topic: max(0, n - counts.get(topic, 0))
            for sent in reports.values() for topic, n in sent.items()}
