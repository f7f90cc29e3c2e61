"""Scenario files for the process tests, built as data and dumped as YAML.

The Fig. 4 triangle with c = 5 m/s (a faster slow mode than the shipped scenario's c = 1)
from the usual start p1 = (-20, 10), p2 = (0, 0), p3 = (5, 12) m; each test changes the
simulator's and the monitor's sections it needs.
"""

import yaml


def triangle_yaml(name, simulator=None, monitor=None):
    """Return the text of a scenario file (ROS 2 parameter YAML) named ``name``.

    ``simulator`` and ``monitor`` update those nodes' sections of the base triangle.
    """
    doc = {
        '/**': {'ros__parameters': {'d1': 30.0, 'd2': 10.0}},
        '/**/simulator': {'ros__parameters': dict(
            {'dt': 0.01, 'initial_positions': [-20.0, 10.0, 0.0, 0.0, 5.0, 12.0]},
            **(simulator or {}))},
        '/**/agent2': {'ros__parameters': {'law': 'triangle', 'c': 5.0, 'theta_deg': 60.0}},
        '/**/monitor': {'ros__parameters': dict(
            {'scenario': name, 'expect_e1': 0.0, 'expect_e2': 0.0, 'expect_angle_deg': 60.0,
             'log_period': 0.0}, **(monitor or {}))},
    }
    return yaml.safe_dump(doc, sort_keys=False)


#: Free-running at 400 Hz (4x real time), an agent silent for 0.5 s held still.
FREE_TRIANGLE = triangle_yaml(
    'process_faults', simulator={'mode': 'free', 'rate_hz': 400.0, 'command_timeout': 0.5},
    monitor={'tolerance_angle_deg': 0.2, 'max_time': 1000.0})
