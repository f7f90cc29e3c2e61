"""Formations of any size, pure: the roster, the chain and ring laws, the stability check.

With three agents in a chain the N-agent law is the paper's, to the last bit of every
command; in local frames it is the world law rotated (the Lemma, for five and six
agents); the stability check's slowest rate of the paper's triangle is eq. Je2's; its
verdict agrees with the linearised loop integrated from a perturbed shape; chains lose
stability as they grow, and the ring holds every random polygon drawn here.
"""

import math

import numpy as np
import pytest

from triflex_core.control import (FormationGains, MeasurementError, ParameterError,
                                  agent_command, formation_velocity)
from triflex_core.formation import (Roster, agent_velocity, formation_velocity_n,
                                    roster_of_gains, roster_of_polygon)
from triflex_core.ring_scale import ScaleFreeRing, design as design_scale_gain
from triflex_core.ring_scale import ring_of_polygon as ring_of_scale_free
from triflex_core.stability import ShapeError, check, desired_shape, rigid_motions
from triflex_core.studies.analysis import slowest_rate
from triflex_core.studies.rings import basin_study, shape_error
from triflex_core.studies.shapes import (is_convex, random_chain, random_convex_polygon,
                                         random_nonconvex_polygon)

pytestmark = pytest.mark.pure

LAWS = [FormationGains(30.0, 10.0, 'flexible'),
        FormationGains(30.0, 10.0, 'biased', mu1=1.0, mu2=-1.0),
        FormationGains(30.0, 10.0, 'biased', mu1=-0.7, mu2=1.3),
        FormationGains(30.0, 10.0, 'triangle', c=1.0, theta=math.pi / 3),
        FormationGains(12.0, 17.0, 'triangle', c=-2.5, theta=-2.0)]


def rotation(a):
    return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])


def test_the_graph_of_a_chain_and_of_a_ring():
    chain = Roster(4, 'chain', (1.0, 2.0, 3.0))
    assert chain.links == ((1, 2), (2, 3), (3, 4))
    assert [chain.neighbours(j) for j in (1, 2, 3, 4)] == [(2,), (1, 3), (2, 4), (3,)]
    assert (chain.end_link(1), chain.lead_link(4)) == (None, None)
    ring = Roster(4, 'ring', (1.0, 2.0, 3.0, 4.0))
    assert ring.links == ((1, 2), (2, 3), (3, 4), (4, 1))
    assert [ring.neighbours(j) for j in (1, 2, 3, 4)] == [(4, 2), (1, 3), (2, 4), (3, 1)]
    assert (ring.end_link(1), ring.lead_link(4), ring.before(1), ring.after(4)) == \
        (4, 4, 4, 1)


@pytest.mark.parametrize('kwargs, words', [
    (dict(n=1, topology='chain', distances=()), 'at least 2 agents'),
    (dict(n=2, topology='ring', distances=(1.0, 1.0)), 'at least 3 agents'),
    (dict(n=3, topology='star', distances=(1.0, 1.0)), 'topology must be one of'),
    (dict(n=4, topology='chain', distances=(1.0, 1.0)), 'has 3 links, so 3 distances, got 2'),
    (dict(n=3, topology='chain', distances=(1.0, -1.0)), 'd2 must be in (0, 10000] m'),
    (dict(n=3, topology='chain', distances=(1.0, 1.0), angles=(0.5, math.nan, math.nan)),
     'agent 1 ends the chain'),
    (dict(n=3, topology='chain', distances=(1.0, 1.0), gains=(0.0, 1.0, 0.0)),
     'agent 2 has an angle gain but no angle'),
    (dict(n=3, topology='chain', distances=(1.0, 1.0), angles=(math.nan, 3.2, math.nan),
          gains=(0.0, 1.0, 0.0)), 'open interval (-180, 180)'),
    (dict(n=3, topology='chain', distances=(1.0, 1.0), angles=(math.nan, 1.0, math.nan),
          gains=(0.0, 101.0, 0.0)), 'agent 2: c must be in [-100, 100] m/s'),
    (dict(n=3, topology='chain', distances=(1.0, 1.0), mu=((1.0, 0.0),) * 3),
     'agent 1: a biased term on a link it does not have'),
])
def test_a_roster_that_is_no_formation_is_refused_with_the_reason(kwargs, words):
    with pytest.raises(ParameterError, match=None) as info:
        Roster(**kwargs)
    assert words in str(info.value)


@pytest.mark.parametrize('gains', LAWS)
def test_three_agents_in_a_chain_are_the_papers_laws_to_the_last_bit(gains):
    roster = roster_of_gains(gains)
    rng = np.random.default_rng(1)
    for _ in range(3000):
        j = int(rng.integers(1, 4))
        seen = {k: (float(rng.uniform(0.0, 60.0)), float(rng.uniform(-4.0, 4.0)))
                for k in roster.neighbours(j)}
        assert agent_velocity(j, seen, roster) == agent_command(j, seen, gains)
    p = rng.normal(size=(200, 3, 2)) * 20.0
    bias = (0.3, -0.2, 0.1, 0.05)          # agent 1 of 2, 2 of 1, 2 of 3, 3 of 2
    pairs = ((0.0, bias[0]), (bias[1], bias[2]), (bias[3], 0.0))
    np.testing.assert_allclose(formation_velocity_n(p, roster, pairs),
                               formation_velocity(p, gains, bias), rtol=0, atol=1e-12)


def test_the_agents_refuse_measurements_that_do_not_fit_their_place():
    ring = roster_of_polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    with pytest.raises(MeasurementError) as info:
        agent_velocity(1, {2: (10.0, 0.0)}, ring)
    assert info.value.kind == 'missing neighbour'
    with pytest.raises(MeasurementError) as info:
        agent_velocity(1, {2: (10.0, 0.0), 4: (10.0, 1.0), 3: (1.0, 0.0)}, ring)
    assert info.value.kind == 'unexpected neighbour'
    with pytest.raises(MeasurementError) as info:
        agent_velocity(2, {1: (math.nan, 0.0), 3: (10.0, 1.0)}, ring)
    assert info.value.kind == 'non-finite'


@pytest.mark.parametrize('roster', [
    Roster(5, 'chain', (30.0, 10.0, 20.0, 15.0), (math.nan, 1.0, -0.5, 2.0, math.nan),
           (0.0, 1.0, 0.7, 2.0, 0.0)),
    roster_of_polygon(random_nonconvex_polygon(6, np.random.default_rng(4)), gain=1.5)])
def test_in_their_own_frames_the_agents_give_the_world_law_rotated(roster):
    """The Lemma after eq. 3flexW, for five and six agents: each agent sees ``R_j (p - o_j)``
    and its command, turned back to the world, is the world law."""
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = rng.normal(size=(roster.n, 2)) * 25.0
        world = formation_velocity_n(p, roster)
        for j in range(1, roster.n + 1):
            r = rotation(rng.uniform(-math.pi, math.pi))
            seen = {}
            for k in roster.neighbours(j):
                rel = r @ (p[k - 1] - p[j - 1])
                seen[k] = (math.hypot(*rel), math.atan2(rel[1], rel[0]))
            u = np.array(agent_velocity(j, seen, roster))
            np.testing.assert_allclose(r.T @ u, world[j - 1], rtol=0, atol=1e-11)


def test_the_desired_shape_of_a_polygon_is_that_polygon():
    rng = np.random.default_rng(3)
    for vertices in (random_convex_polygon(7, rng), random_nonconvex_polygon(9, rng)):
        shape = desired_shape(roster_of_polygon(vertices))
        # the same polygon up to a rigid motion: every pairwise distance agrees
        for q in (vertices, shape):
            q -= q.mean(axis=0)
        dv = np.linalg.norm(vertices[:, None] - vertices[None], axis=-1)
        ds = np.linalg.norm(shape[:, None] - shape[None], axis=-1)
        np.testing.assert_allclose(ds, dv, rtol=0, atol=1e-9)
        assert np.abs(formation_velocity_n(shape, roster_of_polygon(vertices))).max() < 1e-9


def test_a_ring_whose_values_do_not_close_and_a_free_angle_are_refused():
    square = roster_of_polygon([(0, 0), (10, 0), (10, 10), (0, 10)])
    longer = Roster(4, 'ring', (10.0, 10.0, 10.0, 12.0), square.angles, square.gains)
    with pytest.raises(ShapeError, match='do not close the ring: the last link ends 2 m'):
        desired_shape(longer)
    turned = Roster(4, 'ring', square.distances, square.angles[:3] + (1.0,), square.gains)
    with pytest.raises(ShapeError, match='do not describe one polygon'):
        desired_shape(turned)
    flexible = roster_of_gains(FormationGains(30.0, 10.0, 'flexible'))
    with pytest.raises(ShapeError, match='the angle at agent 2 is free'):
        check(flexible)


@pytest.mark.parametrize('c, theta_deg', [(1.0, 60.0), (0.2, 120.0), (5.0, -30.0),
                                          (1.0, 170.0), (-1.0, 60.0)])
def test_the_checks_slowest_rate_of_the_papers_triangle_is_that_of_eq_Je2(c, theta_deg):
    gains = FormationGains(30.0, 10.0, 'triangle', c=c, theta=math.radians(theta_deg))
    verdict = check(roster_of_gains(gains))
    expected = slowest_rate(30.0, 10.0, c, math.radians(theta_deg))
    assert verdict.rate == pytest.approx(expected, abs=1e-7)
    assert verdict.stable == (expected > 1e-6)
    assert len(verdict.eigenvalues) == 3


def _grows(roster: Roster, seconds: float = 400.0, dt: float = 0.05) -> float:
    """Integrate the linearised loop from the desired shape plus a small shape perturbation
    (rigid motions taken out) and return how the perturbation changed (end over start)."""
    from triflex_core.stability import jacobian
    p = desired_shape(roster)
    j = jacobian(roster, p)
    t = rigid_motions(p)
    q, _ = np.linalg.qr(np.concatenate([t, np.eye(len(j))], axis=1))
    q = q[:, 3:len(j)]
    x = q @ np.random.default_rng(5).normal(size=q.shape[1]) * 1e-3
    start = np.linalg.norm(q.T @ x)
    for _ in range(int(seconds / dt)):
        x = x + dt * (j @ x)
    return float(np.linalg.norm(q.T @ x) / start)


def test_the_verdict_agrees_with_the_loop_from_a_perturbed_shape():
    rng = np.random.default_rng(7)
    seen = {True: 0, False: 0}
    for _ in range(40):
        d, th = random_chain(4, rng)
        roster = Roster(4, 'chain', d, th, tuple(0.0 if math.isnan(a) else 2.0 for a in th))
        verdict = check(roster)
        if abs(verdict.rate) < 5e-3:
            continue                       # too slow either way to tell in 400 s
        seen[verdict.stable] += 1
        assert (_grows(roster) < 1.0) == verdict.stable, verdict.describe()
    assert seen[True] >= 5 and seen[False] >= 3, seen


def test_chains_lose_stability_as_they_grow_and_the_check_says_by_which_eigenvalue():
    rng = np.random.default_rng(11)
    unstable = {}
    for n in (4, 6, 10):
        count = 0
        for _ in range(100):
            d, th = random_chain(n, rng)
            verdict = check(Roster(n, 'chain', d, th,
                                   tuple(0.0 if math.isnan(a) else 1.0 for a in th)))
            count += not verdict.stable
            if not verdict.stable:
                assert verdict.eigenvalue.real >= -1e-6
                assert 'not locally exponentially stable: eigenvalue' in verdict.describe()
        unstable[n] = count
    # measured here: about 1 in 5 at n = 4, half at 6, most at 10
    assert 8 <= unstable[4] <= 40 and 30 <= unstable[6] <= 65 and unstable[10] >= 55, unstable
    assert unstable[4] < unstable[6] < unstable[10]


@pytest.mark.parametrize('n', [4, 5, 6, 7, 8, 9, 10])
def test_the_ring_holds_every_random_polygon_drawn(n):
    """At least 99 % required; every one of 60 convex and 60 non-convex polygons held."""
    rng = np.random.default_rng(100 + n)
    for draw in (random_convex_polygon, random_nonconvex_polygon):
        for _ in range(60):
            vertices = draw(n, rng)
            assert is_convex(vertices) == (draw is random_convex_polygon)
            verdict = check(roster_of_polygon(vertices, gain=1.0))
            assert verdict.stable, (draw.__name__, vertices.tolist(), verdict.describe())
            assert len(verdict.eigenvalues) == 2 * n - 3


def test_the_scale_free_ring_in_local_frames_is_its_world_law_rotated():
    ring = ring_of_scale_free(random_nonconvex_polygon(6, np.random.default_rng(8)))
    rng = np.random.default_rng(9)
    for _ in range(30):
        p = rng.normal(size=(6, 2)) * 25.0
        world = ring.velocity(p)
        for j in range(1, 7):
            r = rotation(rng.uniform(-math.pi, math.pi))
            seen = {}
            for k in ((j - 2) % 6 + 1, j % 6 + 1):
                rel = r @ (p[k - 1] - p[j - 1])
                seen[k] = (math.hypot(*rel), math.atan2(rel[1], rel[0]))
            np.testing.assert_allclose(r.T @ np.array(ring.agent_velocity(j, seen)),
                                       world[j - 1], rtol=0, atol=1e-11)


def _pairwise(p):
    return np.linalg.norm(p[:, None] - p[None], axis=-1)


def test_one_distance_rescales_the_scale_free_ring():
    """From the polygon at d1 = its own z_1, set d1 to 1.5 times that: the formation ends
    at the same polygon 1.5 times as large (every pairwise distance, to 1e-6 m)."""
    vertices = random_convex_polygon(5, np.random.default_rng(10))
    ring, verdict = design_scale_gain(ring_of_scale_free(vertices))
    assert verdict.stable
    np.testing.assert_allclose(_pairwise(ring.shape()), _pairwise(vertices), atol=1e-9)
    bigger = ring.with_d1(1.5 * ring.d1)
    p = vertices.copy()
    for _ in range(int(30.0 / verdict.rate / 0.02)):     # 30 time constants, Euler 0.02 s
        p = p + 0.02 * bigger.velocity(p)
    np.testing.assert_allclose(_pairwise(p), 1.5 * _pairwise(vertices), rtol=0, atol=1e-6)


@pytest.mark.parametrize('n', [4, 5, 6, 7, 8, 9, 10])
def test_the_scale_free_ring_holds_every_random_polygon_drawn(n):
    """At least 99 % required; with its scale gain designed, every one of 15 convex and 15
    non-convex polygons held (``tools/stability_study.py``: 4,200 of 4,200, docs/formations.md)."""
    rng = np.random.default_rng(200 + n)
    for draw in (random_convex_polygon, random_nonconvex_polygon):
        for _ in range(15):
            vertices = draw(n, rng)
            _, verdict = design_scale_gain(ring_of_scale_free(vertices))
            assert verdict.stable, (draw.__name__, vertices.tolist(), verdict.describe())


def test_side_ratios_and_angles_that_do_not_close_are_refused():
    ring = ring_of_scale_free([(0, 0), (10, 0), (10, 10), (0, 10)])
    with pytest.raises(ShapeError, match='do not close the polygon'):
        ScaleFreeRing(4, (1.0, 1.0, 1.0, 1.2), ring.angles, ring.d1)


def test_the_shape_error_is_zero_for_a_moved_and_turned_copy_and_sees_the_mirror():
    vertices = random_nonconvex_polygon(7, np.random.default_rng(12))
    moved = vertices @ rotation(0.7).T + np.array([3.0, -4.0])
    assert shape_error(moved, vertices) < 1e-12
    mirrored = vertices * np.array([1.0, -1.0])
    assert shape_error(mirrored, vertices, mirror=True) < 1e-12
    assert shape_error(mirrored, vertices) > 1.0
    assert shape_error(1.1 * vertices, vertices) > 0.05        # no scaling is allowed


def test_random_starts_end_in_the_desired_ring_and_the_times_are_recorded():
    """A square held by the distance ring from 40 random starts within its circle's square:
    the study sorts every start into one class, and those that reach the band reach it
    within the simulated time."""
    ring = roster_of_polygon([(0, 0), (10, 0), (10, 10), (0, 10)], gain=1.0)
    study = basin_study(ring, count=40, seed=1, dt=0.05, t_end=300.0)
    assert study['desired'] + study['mirror'] + study['other'] + study['moving'] == 40
    assert study['desired'] >= 20, study
    assert 0.0 < study['median_time'] <= study['p95_time'] <= 300.0


#: Fixed shapes (the shipped scenarios' and two more): law values -> the check's verdict.
FIXED_SHAPES = {
    'chain5 (stable)': dict(agents=5, topology='chain', law='distance', c=3.0,
                            vertices=[0, 0, 10, 0, 16, 8, 26, 8, 32, 0]),
    'chain5_unstable': dict(agents=5, topology='chain', law='distance', c=1.0,
                            vertices=[0, 0, 10, 0, 21, -1, 18, -14, 7, -7]),
    'another unstable 5-chain': dict(agents=5, topology='chain', law='distance', c=1.0,
                                     vertices=[0, 0, 14, 0, 17, 8, 9, 14, 8, 2]),
    'chain5_unstable closed into a ring': dict(agents=5, topology='ring', law='distance', c=1.0,
                                               vertices=[0, 0, 10, 0, 21, -1, 18, -14, 7, -7]),
    'nonconvex_ring, scale gain -0.3': dict(agents=6, topology='ring', law='scale_free', c=5.0,
                                            d1=20.0, shape_gain=1.0, scale_gain=-0.3,
                                            vertices=[0, 0, 20, 0, 20, -5, 30, 5, 20, 15, 20, 10]),
    'nonconvex_ring, scale gain +0.3': dict(agents=6, topology='ring', law='scale_free', c=5.0,
                                            d1=20.0, shape_gain=1.0, scale_gain=0.3,
                                            vertices=[0, 0, 20, 0, 20, -5, 30, 5, 20, 15, 20, 10]),
}
EXPECTED_STABLE = {'chain5 (stable)': True, 'chain5_unstable': False,
                   'another unstable 5-chain': False, 'chain5_unstable closed into a ring': True,
                   'nonconvex_ring, scale gain -0.3': True,
                   'nonconvex_ring, scale gain +0.3': False}


@pytest.mark.parametrize('name', sorted(FIXED_SHAPES))
def test_the_checks_verdict_agrees_with_a_run_of_the_law_itself(name):
    """The law itself (not its linearisation) from the desired shape moved by 1e-3 of its
    size, Euler 0.05 s for six time constants of the slowest mode (at most 1200 s): over the
    second half the shape error falls for a shape the check calls stable and grows for one
    it calls unstable (studies.rings.perturbed_run)."""
    from triflex_core import laws
    from triflex_core.studies.rings import perturbed_run
    values = dict(d1=30.0, d2=10.0, mu1=0.0, mu2=0.0, theta_deg=60.0, shape_gain=1.0,
                  scale_gain=0.3)
    values.update({k: [float(x) for x in v] if k == 'vertices' else v
                   for k, v in FIXED_SHAPES[name].items()})
    law = laws.build(values)
    verdict = check(law)
    assert verdict.stable == EXPECTED_STABLE[name], verdict.describe()
    start, middle, end, t_end = perturbed_run(law, verdict.rate)
    assert (end < middle) == verdict.stable, (name, start, middle, end, t_end)
