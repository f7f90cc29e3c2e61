"""The centralised reference model and the batch integrator against a solve_ivp loop (NumPy).

Figures of Fig. 4's triangle law (c = 1 m/s, theta = 60 deg, d1 = 30 m, d2 = 10 m) from random
starts (each agent uniform in a 100 m square, seed 0), forward Euler at dt = 0.01 s.
"""

from __future__ import annotations

import math
import time
from typing import Dict

__all__ = ['reference_and_batch']


def reference_and_batch(n_batch: int = 10000, horizon: float = 100.0, n_ivp: int = 20) -> Dict:
    """Speed of the reference model, of the batch integrator and of a per-sample solve_ivp loop.

    Parameters
    ----------
    n_batch : int
        Formations in the batch.
    horizon : float
        Simulated time of every run, s.
    n_ivp : int
        Formations integrated one by one with ``scipy.integrate.solve_ivp`` (RK45) at scipy's
        default and at tight tolerances; 0 skips the comparison.

    Returns
    -------
    dict
        ``reference_steps_per_s`` (1/s), ``batch_formation_steps_per_s`` (1/s),
        ``batch_s_per_formation`` (s), ``ivp`` (per tolerance: ``s_per_formation``,
        ``rhs_evaluations``, ``batch_speedup``) and ``batch_speedup_vs_ivp`` (default
        tolerances).
    """
    from triflex_core.control import FormationGains, formation_velocity
    from triflex_core.studies.analysis import random_initial_positions
    from triflex_core.reference import integrate_batch, simulate
    g = FormationGains(law='triangle', c=1.0, theta=math.radians(60.0))
    dt = 0.01
    steps = int(round(horizon / dt))
    t0 = time.perf_counter()
    simulate([-20, 10, 0, 0, 5, 12], g, dt, steps)
    ref_wall = time.perf_counter() - t0
    p0 = random_initial_positions(n_batch, 50.0, seed=0)
    t0 = time.perf_counter()
    integrate_batch(p0, g, dt, steps)
    batch_wall = time.perf_counter() - t0

    def rhs(_t, y):
        return formation_velocity(y.reshape(3, 2), g).ravel()

    ivp = {}
    tolerances = (('default', {}), ('tight', {'rtol': 1e-6, 'atol': 1e-9}))
    if n_ivp:
        from scipy.integrate import solve_ivp
    for name, tol in (tolerances if n_ivp else ()):
        t0 = time.perf_counter()
        nfev = 0
        for i in range(n_ivp):
            nfev += solve_ivp(rhs, (0.0, horizon), p0[i].ravel(), **tol).nfev
        wall = time.perf_counter() - t0
        ivp[name] = {'tolerances': tol or 'scipy defaults (RK45, rtol 1e-3, atol 1e-6)',
                     's_per_formation': wall / n_ivp, 'rhs_evaluations': nfev / n_ivp,
                     'batch_speedup': (wall / n_ivp) / (batch_wall / n_batch)}
    return {
        'horizon_s': horizon, 'dt': dt,
        'reference_steps_per_s': steps / ref_wall,
        'batch_n': n_batch, 'batch_formation_steps_per_s': n_batch * steps / batch_wall,
        'batch_s_per_formation': batch_wall / n_batch,
        'ivp_n': n_ivp, 'ivp': ivp,
        'batch_speedup_vs_ivp': ivp['default']['batch_speedup'] if ivp else math.nan,
    }
