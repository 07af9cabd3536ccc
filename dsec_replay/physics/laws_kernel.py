"""Compiled per-pair laws of the recompute (numba): every pair's per-sample columns in one pass.

What :func:`dsec_replay.recompute._pair_laws` computes in numpy from a pair's geometry and motion
(~60 whole-array operations per block of pairs, each a pass over fresh (P, N) temporaries): the
projected, tangential and relative speeds, the capped effective mass, the approaching-only
directional energy E_j (eq. 9), its bound Ē_j and the bound's rate (eq. 10), P_ext from the power
balance (eq. 15, causal backward differences), the DSEC-Aware damping and its feasibility
(eqs. 14-18, :func:`dsec_replay.physics.damping.energy_rate_damping`), the impact force (eq. 23),
the Danger Index and its threshold (eq. 26), the hazardous flag; in one loop per pair over the
samples, same formulas in the same operation order.

Own code because a measurement asked for it: the numpy laws were 17 ms of the guidance fixture's
67 ms recompute (30 pairs x 5297 samples). The numpy path stays the reference:
``tests/test_laws_kernel.py`` holds the two equal (1e-12 relative) on the fixtures and on built
cases (both triggers, a fixed clip, damping power given, pairs not monitored or not closable,
immovable directions, penetration, a still robot).

Layout: per-pair constants (:data:`CONSTANTS` rows) as (6, P); float outputs as one (12, P, N)
array and flags as one (3, P, N) array whose rows (:data:`FLOAT_COLUMNS`, :data:`FLAG_COLUMNS`)
are contiguous (P, N) blocks: a pairs-table column is ``out[j].reshape(-1)``, a view.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: rows of the per-pair constants: E_max, E_min (J), lambda (1/m), k_c (N/m), m_h (kg), F_t (N)
CONSTANTS = ("e_max_j", "e_min_j", "decay_per_m", "k_c_npm", "m_h_kg", "f_t_n")
#: rows of the float output
FLOAT_COLUMNS = ("v_proj_mps", "v_tan_mps", "v_rel_mps", "m_eff_kg", "energy_j", "energy_bound_j",
                 "energy_bound_rate_jps", "p_ext_w", "d_dsec_nspm", "f_imp_n", "danger_index_j",
                 "danger_threshold_j")  # fmt: skip
#: rows of the flag output
FLAG_COLUMNS = ("m_eff_capped", "dsec_feasible", "hazardous")
#: :data:`dsec_replay.physics.energy.INVERSE_MASS_EPS_PER_KG` (immovable below it), repeated for numba
_INVERSE_MASS_EPS_PER_KG = 1e-9
#: :data:`dsec_replay.physics.damping.STABILITY_FRACTION`
_STABILITY_FRACTION = 0.5


@njit(cache=True)
def pair_laws(
    t_s: np.ndarray,
    direction: np.ndarray,
    v_point: np.ndarray,
    human_point: np.ndarray,
    distance: np.ndarray,
    inv_mass: np.ndarray,
    closable: np.ndarray,
    monitored: np.ndarray,
    constants: np.ndarray,
    p_damp: np.ndarray,
    dt_s: float,
    paper: bool,
    d_max_nspm: float,
    v_eps_mps: float,
    inv_cap_per_kg: float,
    out: np.ndarray,
    flags: np.ndarray,
) -> int:
    """Every pair's law columns at every sample, in place.

    Args:
        t_s: (N,) sample times (s), strictly increasing.
        direction, v_point, human_point: (3, P, N) unit r_hj, robot point velocity (m/s), human point (m).
        distance: (P, N) m; inv_mass: (P, N) u^T J M^-1 J^T u (1/kg); closable: (P, N);
            monitored: (P,) whether DSEC-Aware may damp the pair.
        constants: (6, P) rows :data:`CONSTANTS`.
        p_damp: (P, N) damping power the recorded controller applied (W), or (0, N): none.
        dt_s: control period (s); paper: the ``"paper"`` trigger (else ``"kkt"``);
            d_max_nspm: a fixed clip of d_c,j (N s/m), or 0: the stability clip 0.5 m_eff / dt.
        v_eps_mps: speed under which no damping is applied; inv_cap_per_kg: 1 / (the robot's total mass).
        out: (12, P, N) output rows :data:`FLOAT_COLUMNS`; flags: (3, P, N) rows :data:`FLAG_COLUMNS`.

    Returns:
        The number of samples whose inverse mass is NaN or +inf (the caller raises).
    """
    n_pairs, n = distance.shape
    has_damp = p_damp.shape[0] == n_pairs
    v_eps_sq = v_eps_mps**2
    bad = 0
    for i in range(n_pairs):
        e_max, e_min, lam = constants[0, i], constants[1, i], constants[2, i]
        k_c, m_h, f_t = constants[3, i], constants[4, i], constants[5, i]
        slope0 = e_max * lam
        base_t = max(f_t, 0.0) * max(f_t, 0.0) / k_c
        mon = monitored[i]
        prev_h0, prev_h1, prev_h2 = human_point[0, i, 0], human_point[1, i, 0], human_point[2, i, 0]
        prev_d = distance[i, 0]
        prev_e = 0.0
        for k in range(n):
            u0, u1, u2 = direction[0, i, k], direction[1, i, k], direction[2, i, k]
            w0, w1, w2 = v_point[0, i, k], v_point[1, i, k], v_point[2, i, k]
            h0, h1, h2 = human_point[0, i, k], human_point[1, i, k], human_point[2, i, k]
            d = distance[i, k]
            inv = inv_mass[i, k]
            if not inv < math.inf:  # NaN or +inf (a negative value is capped, as numpy's path does)
                bad += 1
            v_proj = w0 * u0 + w1 * u1 + w2 * u2
            # causal backward differences (0 at the first sample)
            if k == 0:
                vh0 = vh1 = vh2 = 0.0
                rate_d = 0.0
                step = 1.0
            else:
                step = t_s[k] - t_s[k - 1]
                vh0, vh1, vh2 = (h0 - prev_h0) / step, (h1 - prev_h1) / step, (h2 - prev_h2) / step
                rate_d = (d - prev_d) / step
            v_rel = (w0 - vh0) * u0 + (w1 - vh1) * u1 + (w2 - vh2) * u2
            inv_c = max(inv, inv_cap_per_kg)
            speed = max(v_proj, 0.0)
            energy = 0.5 * (speed * speed) / inv_c if not inv_c < _INVERSE_MASS_EPS_PER_KG else 0.0
            d_pos = max(d, 0.0)
            bound = e_max * -math.expm1(-lam * d_pos) + e_min
            bound_rate = slope0 * math.exp(-lam * d_pos) * rate_d if d > 0.0 else 0.0
            p_ext = (energy - prev_e) / step if k > 0 else 0.0
            if has_damp:
                p_ext = p_ext + p_damp[i, k]
            # the shared energy-rate law (damping.energy_rate_damping), then DSEC's approaching rule
            d_max = d_max_nspm
            if not d_max > 0.0:
                d_max = _STABILITY_FRACTION / (inv_c * dt_s) if inv_c > 0.0 else math.inf
            s = v_proj * v_proj
            numerator = p_ext + (energy - bound) / dt_s - bound_rate
            moving = s >= v_eps_sq
            want = numerator > 0.0
            if paper:
                want = want and energy > bound
            if want and moving:
                required = numerator / s
            elif want:
                required = math.inf
            else:
                required = 0.0
            damp = min(max(required, 0.0), d_max) if moving else 0.0
            feasible = (not want) or (moving and required <= d_max)
            if not v_proj > 0.0:
                damp = 0.0
                feasible = True
            if not (mon and closable[i, k]):
                damp = 0.0
                feasible = True
            f_imp = max(v_rel, 0.0) * math.sqrt(k_c * (m_h / (1.0 + m_h * inv_c)))
            t0, t1, t2 = w0 - v_proj * u0, w1 - v_proj * u1, w2 - v_proj * u2
            # the Danger Index f_D = (m_max / m_h) (m_max / m_r) F^2 / k_c and its threshold (F = F_t),
            # the mass ratios shared (impact.danger_index_j)
            f_pos = max(f_imp, 0.0)
            base = f_pos * f_pos / k_c
            m_r = 1.0 / inv_c if inv_c > 0.0 else math.inf
            if math.isinf(m_r):
                di = math.inf if base > 0.0 else 0.0
                threshold = math.inf if base_t > 0.0 else 0.0
            else:
                m_max = max(m_h, m_r)
                ratio = (m_max / m_h) * (m_max / m_r)
                di = ratio * base
                threshold = ratio * base_t
            out[0, i, k] = v_proj
            out[1, i, k] = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
            out[2, i, k] = v_rel
            out[3, i, k] = m_r
            out[4, i, k] = energy
            out[5, i, k] = bound
            out[6, i, k] = bound_rate
            out[7, i, k] = p_ext
            out[8, i, k] = damp
            out[9, i, k] = f_imp
            out[10, i, k] = di
            out[11, i, k] = threshold
            flags[0, i, k] = inv < inv_c
            flags[1, i, k] = feasible
            flags[2, i, k] = di > threshold
            prev_h0, prev_h1, prev_h2 = h0, h1, h2
            prev_d = d
            prev_e = energy
    return bad
