"""Shared fixtures: an isolated ROS context per test and formation builders.

Run through ``scripts/test.sh``, which sets up the environment and builds
ros_ws first.  Every test that touches DDS gets a fresh rclpy Context on a
domain id no other process on this machine uses, with discovery kept on
localhost.
"""

import os
import pathlib
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))       # the top-level ``tools`` package (not installed by colcon)
SCENARIOS = ROOT / 'ros_ws' / 'src' / 'triflex_sim' / 'scenarios'

try:
    import rclpy  # noqa: F401
    import triflex_sim  # noqa: F401
except ImportError as exc:  # pragma: no cover - only outside scripts/test.sh
    raise pytest.UsageError(f'run the tests with scripts/test.sh ({exc})')

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


@pytest.fixture
def ros_context():
    """A fresh, initialised rclpy Context on a free domain; shut down after."""
    from rclpy.context import Context

    from triflex_agents.domain import free_domain_id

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
