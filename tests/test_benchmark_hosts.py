"""The benchmark's cross-host section (tools/benchmark/hosts.py) with small sizes.

Namespace hosts need root (tools/netns.py); elsewhere the section reports the
reason it was skipped, and so does this test.  It asserts no time, only that
the section measures what it says: every round trip between two hosts, with
a ratio to the same-machine round trip that a working transport gives.
"""

import pytest

from tools.benchmark.hosts import available, cross_host, pingpong_hosts
from tools.benchmark.report import markdown
from tools.benchmark.transport import pingpong_two_processes
from tools.netns import Hosts

REASON = available()
pytestmark = [pytest.mark.pure, pytest.mark.timeout(90)]


def test_the_report_says_why_the_section_was_not_measured():
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0},
                     'hosts': {'skipped': 'network namespaces need root'}})
    assert 'Across hosts' in page and 'Not measured: network namespaces need root.' in page


def test_the_report_has_the_recorders_cost_as_a_ratio_to_the_run_without_it():
    step = {'steps': 10, 'wall_s': 1.0, 'steps_per_s': 10.0}
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0},
                     'recorder': {'without': {**step, 'us_per_step': 1400.0},
                                  'with': {**step, 'us_per_step': 1540.0,
                                           'bag': {'messages': 5, 'holes': {'/metrics': 2}}},
                                  'ratio': 1.1, 'ratios': [1.0, 1.1, 1.2]}})
    assert ('| lockstep step, five processes, with the recorder (bag of 5 messages, steps '
            'missing: /metrics 2) | 1540 us | 1400 us without it, same run | 1.10 (median of '
            '3: 1.00 to 1.20) |') in page, page


def test_the_report_cuts_the_users_run_into_phases_with_and_without_the_bag():
    def run(start, stepping, end):
        return {'start_s': start, 'stepping_s': stepping, 'end_s': end,
                'total_s': start + stepping + end, 'samples': 9751}
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0},
                     'runs': {'with': run(3.0, 12.0, 5.0), 'without': run(1.0, 11.0, 2.0),
                              'ratio': 1.43, 'ratios': [1.2, 1.43, 1.5],
                              'stepping_ratios': [0.98, 1.09, 1.13]}})
    assert ('| `scripts/run.sh` (9751 samples) with its bag | start 3.0 s, stepping 12.0 s, '
            'end 5.0 s: 20.0 s | `--no-bag`: start 1.0 s, stepping 11.0 s, end 2.0 s: 14.0 s | '
            '1.43 (median of 3: 1.20 to 1.50); stepping alone 1.09 (0.98 to 1.13) |') in page


def test_the_report_gives_the_newcomers_wait_against_one_bare_node():
    def probes(p50, p90, top, over):
        return {'probes': 20, 'found': 20, 'p50_s': p50, 'p90_s': p90, 'max_s': top,
                'over_5s': over}
    page = markdown({'date': 'd', 'machine': 'm', 'rmw': 'r', 'pingpong': {}, 'lockstep': {},
                     'free': {}, 'numpy': None, 'scale': {},
                     'baseline_us': {'one_process': 1.0, 'two_processes': 1.0},
                     'discovery': {'run': probes(0.86, 1.5, 1.52, 0),
                                   'baseline': probes(0.77, 1.0, 1.02, 0),
                                   'ratio_p50': 1.12, 'ratio_max': 1.99}})
    assert ('20 fresh participants | p50 0.86 s, p90 1.50 s, max 1.52 s; 0 over 5 s | one '
            'bare node: p50 0.77 s, max 1.02 s | p50 1.12, max 1.99 |') in page, page


@pytest.mark.skipif(REASON is None, reason='namespace hosts can be made here')
def test_without_namespace_hosts_the_section_is_skipped_with_the_reason():
    assert cross_host(300, 200, 1, log=lambda _text: None) == {'skipped': REASON}


@pytest.mark.hosts
@pytest.mark.skipif(REASON is not None, reason=str(REASON))
def test_round_trip_between_two_namespace_hosts_against_the_same_machine_one():
    # the section's first two figures; its third, the lockstep step with one scripts/node.sh
    # per host, is the run of tests/test_hosts.py (five node starts: 7 to 40 s here, more
    # than this file's share of the suite), measured by scripts/benchmark.sh --only hosts
    with Hosts(2) as hosts:
        same = pingpong_two_processes('events', 200)
        rt = pingpong_hosts(hosts, 200)
    assert rt['round_trips'] == 200
    lat = rt['latency_us']
    assert 0 < lat['p50'] <= lat['p99']
    # a veth and a bridge cost neither nothing nor a hundred times a loopback round trip
    # (means of 200 round trips on a shared machine, where a few stalls of 5 ms move a mean)
    ratio = lat['mean'] / same['latency_us']['mean']
    assert 0.1 < ratio < 100, ratio
    print(f"host round trip {lat['mean']:.0f} us = {ratio:.2f} x the same-machine one")
