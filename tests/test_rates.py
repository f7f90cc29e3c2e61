"""The free-running benchmark's scenario and table (tools/benchmark/rates.py), without a run.

The runs themselves take minutes (``python -m tools.benchmark.rates``); here the scenario it
writes is held to the checks a user's scenario gets, and the table to its definition of a
sustained rate (kept within 1 % and p99 command age under one period).
"""

import pytest

from tools.benchmark.rates import free_scenario, table
from triflex_core.validate import validate_text

pytestmark = pytest.mark.pure


def test_the_free_ring_is_a_valid_free_running_scenario(tmp_path):
    text = free_scenario(10, 400.0, 5.0, tmp_path / 'stats.json')
    assert validate_text(text) == []
    assert 'mode: free' in text and 'rate_hz: 400.0' in text and 'agents: 10' in text


def _run(n, rate, kept, p99, rt=500.0):
    return {'n': n, 'requested_hz': rate, 'rate_hz': kept, 'round_trip_us': rt,
            'jitter_ms': {'p99': 0.5}, 'command_age_ms': {'p50': 1.0, 'p99': p99},
            'sustained': kept >= rate * 0.99 and p99 < 1e3 / rate}


def test_the_table_names_the_highest_rate_every_run_sustained():
    runs = [_run(3, 100, 100.0, 2.0), _run(3, 100, 99.5, 3.0),      # both kept, in time
            _run(3, 200, 200.0, 4.0),                               # 4 ms, in a 5 ms period
            _run(3, 400, 399.0, 3.0), _run(3, 400, 380.0, 1.0),     # one short of the rate
            _run(10, 100, 100.0, 12.0)]                             # late
    lines = table(runs)
    assert '| 3 | 100 | 100.0, 99.5 | 0.50, 0.50 | 1.00, 1.00 | 2.00, 3.00 | 4.0, 6.0 | ' \
           '2 of 2 |' in lines
    assert lines[-2:] == ['3 agents: highest rate sustained in every run: 200 Hz',
                          '10 agents: highest rate sustained in every run: none of those tried']
    assert '3 agents: baseline round trip 500 us (two processes, median)' in lines
