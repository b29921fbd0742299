"""The paper's own figures (paper/cp-rpn.tex), printed beside ours in the bench report.

Numbers are copied from the paper, never computed: Table I (dense test maps, 480 x 480), Table II
(ablations, dense maps, "connectivity accuracy") and the sparse/dense times quoted in §IV.
The paper timed the planner only for its baselines (MPT's protocol); see DESIGN §6.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PaperRow:
    """One row of the paper's Table I: success rate (%), mean time (s), region size (px)."""

    method: str
    success_pct: float
    time_s: float
    region_px: int | None


# Table I, "Comparison of different path planning methods".
TABLE1: tuple[PaperRow, ...] = (
    PaperRow("RRT*", 100.00, 5.47, None),
    PaperRow("IRRT*", 100.00, 0.34, None),
    PaperRow("UNet-RRT*", 30.27, 0.18, None),
    PaperRow("MPNet", 92.35, 0.29, None),
    PaperRow("MPT-RRT*", 99.40, 0.19, 18029),
    PaperRow("CP-RPN + Voronoi", 99.60, 0.11, 7187),
)


@dataclass(frozen=True)
class AblationRow:
    """One row of the paper's Table II: connectivity accuracy (%) and time (s).

    ``key`` is the ``--ablation KEY=CKPT`` name that puts our variant beside this row.
    """

    key: str
    variant: str
    accuracy_pct: float
    time_s: float


# Table II, "Ablation study of the proposed CP-RPN" (dense environments).
TABLE2: tuple[AblationRow, ...] = (
    AblationRow("no-dat-no-aux", "w/o DAT & L_conn & L_topo", 87.31, 0.13),
    AblationRow("no-aux", "w/o L_conn & L_topo", 95.83, 0.13),
    AblationRow("no-deconv", "w/o deconvolution decoder", 98.68, 0.14),
    AblationRow("full", "full model", 99.60, 0.11),
)

# §IV ("time and area"): mean planning time (s) per density as quoted in the text.
SPARSE_DENSE_TIME_S: dict[str, dict[str, float]] = {
    "CP-RPN + Voronoi": {"sparse": 0.10, "dense": 0.11},
    "MPT-RRT*": {"sparse": 0.45, "dense": 0.19},
}


def table2_row(key: str) -> AblationRow | None:
    """The Table II row for ablation name ``key`` (see AblationRow.key), or None."""
    for row in TABLE2:
        if row.key == key:
            return row
    return None


def table1_row(method: str) -> PaperRow | None:
    """The Table I row called ``method`` (exact name), or None."""
    for row in TABLE1:
        if row.method == method:
            return row
    return None
