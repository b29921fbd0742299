"""Sample regions of the shipped weights: one held-out problem per map family, the dense forest and
three real maps; columns map + optimal path, network probability, region + planned path.

The problems are the bench's own (``cprpn bench --suite families real dense``: held-out seeds,
seeded far-apart pairs on the real maps), so the picture shows what the tables measure. Each
row's label gives the rung the planner used (0 = inside the raw region) and the region size.

    python benchmarks/region_gallery.py --out docs/region_gallery.png
    python benchmarks/region_gallery.py --weights runs/x/best.pt --out /tmp/g.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cprpn.bench.problem_maps import problem_free, problem_resolution
from cprpn.bench.suites import build_problems, suite_specs
from cprpn.fsutil import atomic_path
from cprpn.planning.learned import LearnedPlanner
from cprpn.planning.problem import Problem
from cprpn.viz import compose_rgb

REAL_MAPS = ("ros/willow-full", "movingai-dev/maze512-8-0", "movingai-dev/ost000a")
CELL_IN = 2.0
DPI = 80


def gallery_problems(n_real: int = 105) -> list:
    """One problem per family suite, the first dense forest problem, and one per REAL_MAPS map
    (its first seeded pair), in that order."""
    fam = build_problems(suite_specs(["families", "dense"], 1))
    real = build_problems(suite_specs(["real"], n_real))
    picks = []
    for stem in REAL_MAPS:
        hit = [p for p in real if p.id == f"real/{stem}/p0"]
        if hit:
            picks.append(hit[0])
    return fam + picks


def draw(out: Path, weights: str | None) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    planner = LearnedPlanner(weights=weights)
    probs = gallery_problems()
    fig = Figure(figsize=(3 * CELL_IN + 1.8, CELL_IN * len(probs) + 0.4))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(probs), 3, left=1.8 / fig.get_figwidth(), right=0.99, bottom=0.01,
                            top=1 - 0.35 / fig.get_figheight(), wspace=0.04, hspace=0.08)
    for c, title in enumerate(("map + optimal path", "network probability", "region + planned path")):
        box = grid[0, c].get_position(fig)
        fig.text((box.x0 + box.x1) / 2, 1 - 0.2 / fig.get_figheight(), title, ha="center", fontsize=10)
    for r, bp in enumerate(probs):
        free = problem_free(bp)
        problem = Problem(free, bp.start, bp.goal, resolution=problem_resolution(bp))
        result = planner.solve(problem)
        proposal = result.proposal
        prob = proposal.prob_on_map() if proposal is not None else np.zeros(free.shape, np.float32)
        region = proposal.region if proposal is not None else None
        cells = (compose_rgb(free), compose_rgb(free, prob=prob), compose_rgb(free, region=region))
        lines = (bp.ref_path, None, result.path)
        for c, (img, line) in enumerate(zip(cells, lines)):
            ax = fig.add_subplot(grid[r, c])
            ax.set_axis_off()
            ax.imshow(img, interpolation="antialiased")
            if line is not None and len(line):
                p = np.asarray(line, float)
                ax.plot(p[:, 0], p[:, 1], "-", color="#d62728", lw=1.2)
            for pt, col in ((bp.start, "#2ca02c"), (bp.goal, "#1f77b4")):
                ax.plot(pt[0], pt[1], "o", color=col, ms=3)
        box = grid[r, 0].get_position(fig)
        px = int(np.count_nonzero(region)) if region is not None else 0
        label = bp.id.rsplit("/", 1)[0].replace("family-", "")
        fig.text(0.08 / fig.get_figwidth(), (box.y0 + box.y1) / 2,
                 f"{label}\n{free.shape[1]}x{free.shape[0]} px\nrung {result.rung}, {px:,} px",
                 fontsize=8, va="center")
    with atomic_path(out) as tmp:
        fig.savefig(tmp, dpi=DPI, format=out.suffix.lstrip(".") or "png")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/region_gallery.png"))
    ap.add_argument("--weights", help="checkpoint (default: the shipped weights)")
    args = ap.parse_args()
    print(draw(args.out, args.weights))


if __name__ == "__main__":
    main()
