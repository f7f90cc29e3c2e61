"""Shared fixtures: an isolated ROS context per test and formation builders.

Run through ``scripts/test.sh``, which sets up the environment and builds
ros_ws first.  Every test that touches DDS gets a fresh rclpy Context on a
domain id no other process on this machine uses, with discovery kept on
localhost.
"""

import os
import sys

import pytest

from tools.paths import ROOT, SCENARIOS

try:
    import rclpy  # noqa: F401
    import triflex_sim  # noqa: F401
except ImportError as exc:  # pragma: no cover - only outside scripts/test.sh
    raise pytest.UsageError(f'run the tests with scripts/test.sh ({exc})')

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

#: The kinds of test (pytest.ini's markers), lightest first: every test has one, its
#: function's own or else its module's (``pytestmark``).
KINDS = ('pure', 'graph', 'processes', 'hosts')
#: Fixtures that make a ROS graph in this process: not for a pure test.
GRAPH_FIXTURES = {'ros_context', 'formation'}


def kind_of(item) -> str:
    """The kind of a collected test: its nearest kind marker, or '' if it has none."""
    return next((m.name for m in item.iter_markers() if m.name in KINDS), '')


def pytest_collection_modifyitems(config, items):
    """Refuse a test without a kind, and a pure test that asks for a ROS graph."""
    bad = [f'{item.nodeid}: no kind (mark it {", ".join(KINDS)}: pytest.ini)'
           for item in items if not kind_of(item)]
    for item in items:
        graph = sorted(GRAPH_FIXTURES & set(item.fixturenames))
        if graph and kind_of(item) == 'pure':
            bad.append(f'{item.nodeid}: marked pure but uses {graph}')
    if bad:
        raise pytest.UsageError('\n'.join(bad))


_PURE = {'test': None}


def _no_process_in_a_pure_test(event, args):
    if _PURE['test'] is not None and event in ('subprocess.Popen', 'os.posix_spawn', 'os.exec',
                                               'os.fork'):
        raise RuntimeError(f'{_PURE["test"]} is marked pure but starts a process ({event})')


sys.addaudithook(_no_process_in_a_pure_test)


@pytest.fixture(autouse=True)
def _kind_holds(request):
    """A pure test that starts a process fails: the kind is a promise ``-m pure`` keeps."""
    _PURE['test'] = request.node.nodeid if kind_of(request.node) == 'pure' else None
    try:
        yield
    finally:
        _PURE['test'] = None


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context on a free domain; shut down after."""
    from rclpy.context import Context

    from triflex_ros.domain import free_domain_id

    context = Context()
    rclpy.init(context=context, domain_id=free_domain_id())
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture
def formation(ros_context, tmp_path):
    """Build the five nodes of a scenario in this process; see formation.py.

    ``scenario`` is a shipped scenario's name or the text of a scenario file (YAML).
    """
    from formation import Formation

    built = []

    def make(scenario, **overrides):
        path = SCENARIOS / f'{scenario}.yaml'
        if '\n' in scenario:
            path = tmp_path / f'scenario{len(built)}.yaml'
            path.write_text(scenario)
        f = Formation(ros_context, path, **overrides)
        built.append(f)
        return f

    try:
        yield make
    finally:
        for f in built:
            f.close()


@pytest.fixture(scope='session')
def scenario(tmp_path_factory):
    """The Fig. 4 scenario with ``max_time`` 10 s (1001 samples, lockstep), as a file: the
    formation that tests/test_hosts.py and tests/test_secure.py run across hosts."""
    text = (SCENARIOS / 'fig4_triangle.yaml').read_text()
    assert 'max_time: 300.0' in text
    path = tmp_path_factory.mktemp('scenario') / 'fig4_short.yaml'
    path.write_text(text.replace('max_time: 300.0', 'max_time: 10.0'))
    return path


@pytest.fixture(scope='session')
def one_machine(scenario, tmp_path_factory):
    """The CSV of :func:`scenario` run on one machine by ``scripts/run.sh`` (the default
    set-up), once per session for every test that compares a run across hosts with it.
    ``--no-bag``: a recorder changes no step of a lockstep run, only its wall time (the
    default Fig. 4 run's CSV with and without it: the same bytes, twice)."""
    import subprocess

    out = tmp_path_factory.mktemp('one_machine') / 'run'
    env = dict(os.environ)
    env.pop('ROS_DOMAIN_ID', None)
    proc = subprocess.run([str(ROOT / 'scripts' / 'run.sh'), str(scenario), '--out', str(out),
                           '--timeout', '60', '--no-bag'],
                          env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                          text=True, timeout=80)
    assert proc.returncode == 0, proc.stdout[-3000:]
    # Without the bag the run still draws its picture (it once did only with a recorder).
    assert f'  picture: {out / "formation.png"}' in proc.stdout, proc.stdout[-3000:]
    return (out / 'metrics.csv').read_bytes()
