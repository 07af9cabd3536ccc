"""Per-run constants of a simulation: the primitive/body pairs and their parameters as arrays.

Shared by the compiled (:mod:`dsec_replay.sim.compiled`) and reference
(:mod:`dsec_replay.sim.reference`) implementations of the simulator, so both start from the
same numbers.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from dsec_replay.model.primitives import Box, Capsule, Primitive
from dsec_replay.model.robot import RobotModel
from dsec_replay.sim.contact import LinearSpring
from dsec_replay.sim.spec import Body

if TYPE_CHECKING:
    from dsec_replay.sim.engine import Simulator

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
BoolArray = NDArray[np.bool_]


class Layout:
    """Static per-run arrays: primitives, bodies and their pairs."""

    def __init__(self, model: RobotModel, primitives: Sequence[Primitive], bodies: Sequence[Body]) -> None:
        self.prims = list(primitives)
        jids, f_rot, f_off = model.link_frames([p.link for p in self.prims])
        self.prim_joint = jids
        # shape frame in its parent joint frame: (R_f R_p, t_f + R_f t_p)
        self.prim_rot = np.einsum("pij,pjk->pik", f_rot, np.stack([p.rotation for p in self.prims]))
        self.prim_off = f_off + np.einsum("pij,pj->pi", f_rot, np.stack([p.translation_m for p in self.prims]))
        self.is_box = np.array([isinstance(p.shape, Box) for p in self.prims])
        self.half_len = np.array([0.5 * p.shape.length_m if isinstance(p.shape, Capsule) else 0.0 for p in self.prims])
        self.radius = np.array([0.0 if isinstance(p.shape, Box) else p.shape.radius_m for p in self.prims])  # type: ignore[union-attr]
        self.masks = np.stack([model.support_mask(p.link) for p in self.prims]).astype(float)
        base = model.base_dof_mask()
        # primitives that only the planar base moves (or nothing moves): their height never changes
        self.planar_only = np.array([not np.any(m[~base]) for m in self.masks.astype(bool)], dtype=bool)
        nb = len(bodies)
        self.pair_prim = np.repeat(np.arange(len(self.prims)), nb)
        self.pair_body = np.tile(np.arange(nb), len(self.prims))
        self.names = [f"{self.prims[i].name}~{bodies[b].name}" for i, b in zip(self.pair_prim, self.pair_body, strict=True)]
        self.round_pairs = np.where(~self.is_box[self.pair_prim])[0]
        self.box_pairs = np.where(self.is_box[self.pair_prim])[0]
        self.half_extents = np.array(
            [p.shape.half_extents_m if isinstance(p.shape, Box) else (0.0, 0.0, 0.0) for p in self.prims], dtype=float
        )
        self.body_radius = np.array([b.radius_m for b in bodies])
        self.monitored = np.array([bodies[b].region is not None for b in self.pair_body], dtype=bool)
        self.body_names = [b.name for b in bodies]
        self.contact = np.array([bodies[b].contact is not None for b in self.pair_body], dtype=bool)
        # groups of pairs sharing (link, body): the law acts at the closest pair of each group
        keys = [(self.prims[p].link, int(b)) for p, b in zip(self.pair_prim, self.pair_body, strict=True)]
        uniq = sorted(set(keys))
        self.group = np.array([uniq.index(k) for k in keys])
        self.n_groups = len(uniq)

    def closest_of_link(self, distance: FloatArray) -> FloatArray:
        """(T, P) 1.0 where the pair is its (link, body) group's closest one at this step, else 0.0."""
        n_runs = distance.shape[0]
        best = np.full((n_runs, self.n_groups), np.inf)
        np.minimum.at(best, (slice(None), self.group), distance)  # type: ignore[arg-type]  # numpy stubs: tuple index
        winner = distance <= best[:, self.group]
        # ties: keep the first pair of the group only
        out = np.zeros_like(distance)
        seen = np.zeros((n_runs, self.n_groups), dtype=bool)
        for p in range(distance.shape[1]):
            g = self.group[p]
            take = winner[:, p] & ~seen[:, g]
            out[take, p] = 1.0
            seen[:, g] |= take
        return out




@dataclass(frozen=True)
class RunConstants:
    """Arrays of one body layout (see :func:`run_constants`): per pair (P), per body (B)."""

    sim: Simulator
    lay: Layout
    mon: IntArray  # monitored pairs (a human part with an ISO region)
    damped: BoolArray  # (P,) pairs DSEC-Aware may damp
    e_max: FloatArray  # (P,) bound parameters (J, J, 1/m) of monitored pairs
    e_min: FloatArray
    lam: FloatArray
    k_c: FloatArray  # (P,) region stiffness (N/m) and effective mass (kg) of monitored pairs
    m_h: FloatArray
    k_contact: FloatArray  # (P,) contact stiffness (N/m)
    contact_pair: FloatArray  # (P,) 1.0 where the body has a contact law
    k_lin: FloatArray  # (P,) stiffness of linear-spring contacts (N/m), 0 otherwise
    sensed_pair: FloatArray  # (P,) 1.0 where the wrist sensor measures the contact
    body_mass: FloatArray  # (B,) kg
    kinematic: BoolArray  # (B,) follows its path exactly
    until_contact: BoolArray  # (B,) kinematic until its first contact
    coupling_k: FloatArray  # (B,) N/m
    coupling_d: FloatArray  # (B,) N s/m
    resistance: FloatArray  # (B,) N
    axes_free: FloatArray  # (B, 3) 1.0 along the axes a dynamic body moves
    nonlinear_bodies: list[int]  # bodies with a contact law other than the linear spring
    arm_idx: IntArray
    base_idx: IntArray
    base_gain: FloatArray  # (3,) N s/m, N s/m, N m s/rad
    base_lim: FloatArray  # (3,) N, N, N m


def run_constants(sim: Simulator, bodies: Sequence[Body]) -> RunConstants:
    """The per-pair and per-body arrays of a run with these bodies."""
    model = sim.model
    law = sim.config.law
    imp = sim.config.impedance
    nb = len(bodies)
    lay = Layout(model, sim.primitives, bodies)
    n_pairs = len(lay.names)
    mon = np.where(lay.monitored)[0]
    # pairs DSEC-Aware may damp: monitored and allowed by the law's exclude/include patterns
    damped = np.array(
        [bool(lay.monitored[i]) and law.monitors(lay.prims[lay.pair_prim[i]].name, lay.prims[lay.pair_prim[i]].link,
                                                 lay.body_names[lay.pair_body[i]]) for i in range(n_pairs)],
        dtype=bool,
    )  # fmt: skip
    # per pair: bound parameters and region constants (monitored pairs only)
    e_max = np.zeros(n_pairs)
    e_min = np.ones(n_pairs)
    lam = np.ones(n_pairs)
    k_c = np.ones(n_pairs)
    m_h = np.ones(n_pairs)
    for i in mon:
        bp, kc, mh = sim.bound_of_region(str(bodies[lay.pair_body[i]].region))
        e_max[i], e_min[i], lam[i], k_c[i], m_h[i] = bp.e_max_j, bp.e_min_j, bp.decay_per_m, kc, mh
    k_contact = np.array(
        [getattr(bodies[b].contact, "k_npm", getattr(bodies[b].contact, "k", 0.0)) for b in lay.pair_body], dtype=float
    )
    contact_pair = lay.contact.astype(float)
    body_mass = np.array([b.mass_kg for b in bodies], dtype=float)
    kinematic = np.array([b.kinematic for b in bodies], dtype=bool)
    until_contact = np.array([b.kinematic_until_contact and not b.kinematic for b in bodies], dtype=bool)
    free_object = np.array([b.coupling_npm == 0.0 and b.attach_to_ee_m is None for b in bodies], dtype=bool)
    coupling_k = np.array([0.0 if b.kinematic else b.coupling_npm for b in bodies], dtype=float)
    coupling_d = np.array([0.0 if b.kinematic else b.coupling_nspm for b in bodies], dtype=float)
    resistance = np.array([b.resistance_n for b in bodies], dtype=float)
    axes_free = np.array([b.motion_axes for b in bodies], dtype=float).reshape(nb, 3)
    axes_free[free_object, 2] = 0.0  # free objects roll on the floor
    linear_body = np.array([isinstance(b.contact, LinearSpring) for b in bodies], dtype=bool)
    nonlinear_bodies = [i for i, b in enumerate(bodies) if b.contact is not None and not linear_body[i]]
    k_lin = np.where(linear_body[lay.pair_body], k_contact, 0.0) * contact_pair
    sensed_pair = np.array([lay.prims[p].link in sim.sensed_links for p in lay.pair_prim], dtype=float)
    return RunConstants(
        sim, lay, mon, damped, e_max, e_min, lam, k_c, m_h, k_contact, contact_pair, k_lin, sensed_pair, body_mass,
        kinematic, until_contact, coupling_k, coupling_d, resistance, axes_free, nonlinear_bodies,
        np.where(~sim.base_mask)[0], np.where(sim.base_mask)[0], np.asarray(imp.base_gain, dtype=float),
        np.asarray(imp.base_limit, dtype=float),
    )  # fmt: skip


def primitive_heights(lay: Layout, joint_rotation: FloatArray, joint_translation_m: FloatArray) -> FloatArray:
    """(T, Pp, 2) lowest and highest world z (m) of every primitive, joint placements (T, nj, 3, 3) / (T, nj, 3)."""
    link_r = joint_rotation[:, lay.prim_joint]
    link_t = joint_translation_m[:, lay.prim_joint]
    rot = link_r @ lay.prim_rot[None]
    centre_z = (link_t + np.einsum("tpij,pj->tpi", link_r, lay.prim_off))[..., 2]
    # box: sum_k |R_zk| h_k; capsule: |axis_z| L/2 + r; sphere: r
    box_half = np.einsum("tpk,pk->tp", np.abs(rot[:, :, 2, :]), lay.half_extents)
    round_half = np.abs(rot[:, :, 2, 2]) * lay.half_len[None] + lay.radius[None]
    half = np.where(lay.is_box[None], box_half, round_half)
    return np.stack([centre_z - half, centre_z + half], axis=-1)

