"""What the per-run figures draw, selected from an analysis (no drawing, no physics here).

:func:`figure_data` picks from an :class:`~dsec_replay.analysis.Analysis` the few series the four
figures of :mod:`dsec_replay.render.figures` show: each source's contact force, the rows of the
pairs they plot (each source's worst-contact pair and the internal-states pair), the end-effector
path per source (computed by the analysis: ``Analysis.ee_path_m``), the base footprint and the
tracked body parts. The result is small and picklable, so that the figures can be drawn in a
worker process (:mod:`dsec_replay.render.figure_worker`) while the parent writes the tables and
the timeline: the whole pairs table (tens of columns, every pair, every source) never crosses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from dsec_replay.model.primitives import Box

if TYPE_CHECKING:
    from dsec_replay.analysis import Analysis

#: Robot-table columns the figures read.
ROBOT_COLUMNS = ("source", "time_ns", "contact_force_n", "base_x", "base_y", "base_yaw")
#: Pairs-table columns the figures read.
PAIR_COLUMNS = ("time_ns", "body_region", "controller_state", "px", "py", "energy_j", "energy_bound_j", "p_ext_w",
                "p_damp_w", "v_proj_mps", "v_tan_mps", "d_dsec_nspm", "f_imp_n", "danger_index_j")  # fmt: skip


@dataclass(frozen=True)
class HumanPath:
    """A tracked body part as the path figure shows it: name, region and its valid points (m)."""

    name: str
    region: str
    points_m: NDArray[np.float64]


@dataclass(frozen=True)
class FigureData:
    """The inputs of the four figures (see the module docstring)."""

    metrics: dict[str, Any]
    #: per source (in the analysis' order) the ``ROBOT_COLUMNS`` present
    robot: pd.DataFrame
    #: (source, pair) -> that pair's rows of the pairs table, ``PAIR_COLUMNS`` present
    pair_rows: dict[tuple[str, str], pd.DataFrame]
    #: the first pair of the pairs table ('' when there is none): the last fallback of the plotted pair
    first_pair: str
    ee_link: str
    #: source -> end-effector position (N, 3) in m on that source's robot rows
    ee_path_m: dict[str, NDArray[np.float64]]
    #: (half length x, half width y, offset x, offset y) in m of the base link's box, if any
    footprint: tuple[float, float, float, float] | None
    humans: list[HumanPath] = field(default_factory=list)

    def rows(self, source: str, pair: str) -> pd.DataFrame:
        """The rows of ``pair`` in ``source`` (empty when the figures did not ask for them)."""
        got = self.pair_rows.get((source, pair))
        return got if got is not None else pd.DataFrame({c: [] for c in PAIR_COLUMNS})


def _footprint(analysis: Analysis) -> tuple[float, float, float, float] | None:
    model = analysis.model
    base = model.link_names[0] if model.link_names else None
    for prim in analysis.primitives:
        if prim.link == base and isinstance(prim.shape, Box):
            hx, hy, _ = prim.shape.half_extents_m
            return hx, hy, prim.xyz_m[0], prim.xyz_m[1]
    return None


def ee_path(analysis: Analysis, link: str) -> dict[str, NDArray[np.float64]]:
    """End-effector position (m) per source: the analysis' own where it has them, else from the
    robot table's coordinates (forward kinematics; analyses built before ``ee_path_m``)."""
    from dsec_replay.model.robot import BASE_COORDINATES

    have = getattr(analysis, "ee_path_m", None) or {}
    model = analysis.model
    out: dict[str, NDArray[np.float64]] = {}
    for source, grp in analysis.robot.groupby("source", sort=False):
        s = str(source)
        if s in have and len(have[s]) == len(grp):
            out[s] = np.asarray(have[s], dtype=float)
            continue
        q = np.zeros((len(grp), model.nv))
        for i, name in enumerate(model.coordinate_names):
            col = name if name in BASE_COORDINATES else f"q_{name}"
            q[:, i] = grp[col].to_numpy() if col in grp else 0.0
        _, out[s] = model.link_placement(model.kinematics(q), link)
    return out


def _wanted_pairs(analysis: Analysis) -> set[tuple[str, str]]:
    from dsec_replay.render.figures import plotted_pair

    wanted = {plotted_pair(analysis)}
    for source, s in analysis.metrics["sources"].items():
        w = s.get("worst_contact")
        if w:
            wanted.add((str(source), str(w["pair"])))
    return wanted


def figure_data(analysis: Analysis | FigureData) -> FigureData:
    """The figures' inputs from ``analysis`` (returned as is when it already is a FigureData)."""
    if isinstance(analysis, FigureData):
        return analysis
    from dsec_replay.run_inputs import end_effector_link

    link = end_effector_link(analysis.model)
    robot = analysis.robot[[c for c in ROBOT_COLUMNS if c in analysis.robot]]
    first = analysis.source_pairs("recorded")
    rows: dict[tuple[str, str], pd.DataFrame] = {}
    for source, pair in sorted(_wanted_pairs(analysis)):
        pairs = analysis.source_pairs(source)
        cols = [c for c in PAIR_COLUMNS if c in pairs]
        # compared on the categorical's codes: the column as a NumPy array was one Python string
        # per row (~55 MB for a 30 s recording's 450 k rows)
        mask = (pairs["pair"] == pair).to_numpy(dtype=bool) if "pair" in pairs else np.zeros(len(pairs), dtype=bool)
        rows[(source, pair)] = pairs.loc[mask, cols].reset_index(drop=True)
    humans = []
    for name, part in analysis.run_table.human_parts().items():
        pts = part.point_m[part.valid & np.all(np.isfinite(part.point_m), axis=1)]
        humans.append(HumanPath(str(name), str(part.region), np.asarray(pts, dtype=float)))
    return FigureData(
        metrics=analysis.metrics, robot=robot.reset_index(drop=True), pair_rows=rows,
        first_pair=str(first["pair"].iloc[0]) if len(first) else "", ee_link=link,
        ee_path_m=ee_path(analysis, link), footprint=_footprint(analysis), humans=humans,
    )  # fmt: skip
