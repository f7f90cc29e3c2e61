"""The benchmark's cross-host section (tools/benchmark/hosts.py) with small sizes.

Namespace hosts need root (tools/netns.py); elsewhere the section reports the
reason it was skipped, and so does this test.  It asserts no time, only that
the section measures what it says: every round trip between the two hosts,
every step of the run across five, and ratios a working transport gives.
"""

import pytest

from tools.benchmark.hosts import available, cross_host
from tools.benchmark.report import markdown

REASON = available()
pytestmark = pytest.mark.timeout(90)


def test_cross_host_section_skips_with_the_reason_without_namespaces(monkeypatch):
    monkeypatch.setattr('tools.benchmark.hosts.available', lambda: 'no root here')
    assert cross_host(300, 200, 1, log=lambda _text: None) == {'skipped': 'no root here'}
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0},
                     'hosts': {'skipped': 'no root here'}})
    assert 'Across hosts' in page and 'Not measured: no root here.' in page


@pytest.mark.skipif(REASON is not None, reason=str(REASON))
def test_cross_host_section_measures_round_trips_and_steps_across_namespace_hosts():
    lines = []
    r = cross_host(300, 200, 1, log=lines.append)
    assert r['hosts'] == 5 and r['network'] == 'lan' and len(r['rounds']) == 1, r
    assert r['host_rt']['round_trips'] == 200
    assert r['lockstep']['steps'] >= 299           # the monitor's samples, t = 0 included
    lat = r['host_rt']['latency_us']
    assert 0 < lat['p50'] <= lat['p99']
    # a veth and a bridge cost neither nothing nor a hundred times a loopback round trip; a
    # step holds a round trip (measurements out, commands back) and more, but these are means
    # of 200 round trips on a shared machine, where a few stalls of 5 ms move a mean: wide bounds
    assert 0.1 < r['rt_ratio'] < 100, r['rt_ratio']
    assert 0.5 < r['step_ratio'] < 100, r['step_ratio']
    assert r['step_ratio'] == r['step_ratios'][0]
    assert any('across hosts' in line for line in lines), lines
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0}, 'hosts': r})
    assert '| lockstep step across 5 namespace hosts |' in page
    print(f"host round trip {lat['mean']:.0f} us = {r['rt_ratio']:.2f} x the same-machine one; "
          f"five-host step {r['lockstep']['us_per_step']:.0f} us = {r['step_ratio']:.2f} "
          'host round trips')
