"""A picture of the training map families: a row of samples per family (issue 11, part 1).

Rows: the paper's dense and sparse forests, then every family of ``cprpn.maps.families``. Each
row shows seeds 0-3 at 480 x 480 px and seed 4 at 160 x 480 px (families accept any aspect ratio;
forests are square only, so their last cell is left empty). Maps are drawn as generated (not
inflated), obstacles dark; each row is labelled with the mean blocked share of its samples.

    python benchmarks/family_gallery.py --out docs/families.png
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cprpn.fsutil import atomic_path
from cprpn.maps.families import FAMILIES, generate
from cprpn.maps.forest import MAP_SIZE_PX, random_forest
from cprpn.viz import compose_rgb

SQUARE_SEEDS = (0, 1, 2, 3)
WIDE_SEED, WIDE_SHAPE = 4, (160, 480)
CELL_IN = 1.6   # inches per square cell
LABEL_IN = 1.6  # inches left of the maps for the row labels
DPI = 90


def rows() -> list[tuple[str, list[np.ndarray | None]]]:
    """(label, maps) per row: the forests, then every family; None = an empty cell."""
    out = [(f"forest ({d})", [random_forest(s, d).occupied for s in SQUARE_SEEDS] + [None])
           for d in ("dense", "sparse")]
    for name in FAMILIES:
        maps = [generate(name, s, (MAP_SIZE_PX, MAP_SIZE_PX)).occupied for s in SQUARE_SEEDS]
        out.append((name, maps + [generate(name, WIDE_SEED, WIDE_SHAPE).occupied]))
    return out


def draw(out: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    table = rows()
    n_sq = len(SQUARE_SEEDS)
    wide = WIDE_SHAPE[1] / WIDE_SHAPE[0]
    fig = Figure(figsize=(CELL_IN * (n_sq + wide) + LABEL_IN, CELL_IN * len(table) + 0.5))
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(len(table), n_sq + 1, width_ratios=[1] * n_sq + [wide],
                            left=LABEL_IN / fig.get_figwidth(), right=0.99, bottom=0.01,
                            top=1 - 0.45 / fig.get_figheight(), wspace=0.05, hspace=0.08)
    for r, (label, maps) in enumerate(table):
        for c, occ in enumerate(maps):
            ax = fig.add_subplot(grid[r, c])
            ax.set_axis_off()
            if occ is not None:
                ax.imshow(compose_rgb(~occ), interpolation="antialiased")
        box = grid[r, 0].get_position(fig)
        blocked = np.mean([m.mean() for m in maps if m is not None])
        fig.text(0.1 / fig.get_figwidth(), (box.y0 + box.y1) / 2,
                 f"{label}\n{100 * blocked:.0f} % blocked", fontsize=10, va="center")
    fig.suptitle(f"Map families as generated (0.05 m/px, not inflated): seeds 0-3 at "
                 f"{MAP_SIZE_PX} x {MAP_SIZE_PX} px, seed {WIDE_SEED} at {WIDE_SHAPE[0]} x "
                 f"{WIDE_SHAPE[1]} px", fontsize=11, y=1 - 0.12 / fig.get_figheight())
    with atomic_path(out) as tmp:
        if out.suffix.lower() == ".png":  # a 64-colour palette: a tenth of the bytes, same look
            import io

            from PIL import Image
            buf = io.BytesIO()
            fig.savefig(buf, dpi=DPI, format="png")
            Image.open(buf).convert("RGB").quantize(64).save(tmp, optimize=True)
        else:
            fig.savefig(tmp, dpi=DPI)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=Path("docs/families.png"), help="picture to write")
    print(draw(ap.parse_args().out))


if __name__ == "__main__":
    main()
