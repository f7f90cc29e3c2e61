"""The CPU sampler of tools/benchmark/cpu.py, on this test's own process (no DDS graph).

The lockstep runs it samples take a minute (``python -m tools.benchmark.cpu``); here its
reading of ``/proc`` is held to ``os.times`` and its arithmetic to a case worked by hand.
"""

import os
import time

import pytest

from tools.benchmark.cpu import Sampler, cpu_seconds, table

pytestmark = pytest.mark.pure


def _burn(seconds: float) -> None:
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


def test_cpu_seconds_follows_the_process_cpu_time():
    before, t0 = cpu_seconds(os.getpid()), os.times()
    _burn(0.3)
    after, t1 = cpu_seconds(os.getpid()), os.times()
    used = (t1.user + t1.system) - (t0.user + t0.system)
    assert after - before == pytest.approx(used, abs=0.03)      # both in clock ticks (10 ms)
    assert cpu_seconds(os.getpid(), os.getpid()) is not None     # the main thread alone
    assert cpu_seconds(2 ** 22 + 12345) is None                   # no such process


def test_shares_are_taken_over_the_middle_third():
    s = Sampler([])
    # process a uses half a core throughout; b appears late and is left out of a window
    # that does not hold it at both ends
    s.samples = [(float(t), {'a (1)': 0.5 * t, **({'b (2)': t} if t >= 5 else {})})
                 for t in range(9)]
    assert s.shares() == {'a (1)': pytest.approx(0.5)}
    s.samples = s.samples[:5]
    with pytest.raises(RuntimeError, match='only 5 samples'):
        s.shares()


def test_the_table_lists_each_role_with_the_step():
    result = {'bare': {'us_per_step': 900.0, 'cpu_us_per_step': {'agent1 (10)': 281.2,
                                                                 'simulator': 400.0}},
              'triflex': {'us_per_step': 2200.0, 'cpu_us_per_step': {'agent1 (20)': 595.0,
                                                                     'monitor (21)': 566.0}}}
    assert table(result) == ['| process | bare pattern, CPU us/step | triflex, CPU us/step |',
                             '|---|---|---|', '| agent1 | 281 | 595 |', '| monitor | - | 566 |',
                             '| simulator | 400 | - |', '| **the step (wall)** | 900 | 2200 |']
