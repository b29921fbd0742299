"""Every picture cprpn draws (algorithms never plot; they return data and this module draws it).

``render`` draws one map with any of: a region (translucent fill), a probability map (colormap
over free space, with a colour bar), one or several paths (thick polylines, a legend when there
are several or when they are named), start (green disc) and goal (red disc), and a title.
Obstacles are dark, free space light. Matplotlib's Agg canvas is used directly (no pyplot, no
display, no global state), and the file is written to a temporary name and renamed into place.
Pixel centres sit at integer coordinates, so a path in (x, y) pixel points lands on its pixels.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from cprpn.errors import CprpnError

OBSTACLE_RGB = (0.16, 0.17, 0.20)
FREE_RGB = (0.96, 0.96, 0.94)
REGION_RGB = (0.16, 0.55, 0.95)
REGION_ALPHA = 0.45
PROB_ALPHA = 0.75
PATH_COLOURS = ("#e8590c", "#7048e8", "#0ca678", "#d6336c", "#1c7ed6", "#f59f00", "#495057")
START_RGB = "#2f9e44"
GOAL_RGB = "#e03131"
TARGET_LONG_SIDE_PX = 720  # default picture size: the map's longer side is drawn this many px
DPI = 100


def _mask(name: str, a, shape: tuple[int, int]) -> np.ndarray:
    m = np.asarray(a)
    if m.shape != shape:
        raise CprpnError(f"{name} has shape {m.shape}, the map is {shape}")
    return m


def _as_path(name: str, p) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.size == 0:
        return a.reshape(0, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise CprpnError(f"{name} must be an (N, 2) array of (x, y) points, got shape {a.shape}")
    return a


def compose_rgb(free: np.ndarray, region: np.ndarray | None = None,
                prob: np.ndarray | None = None, cmap: str = "viridis") -> np.ndarray:
    """(H, W, 3) float image: obstacles dark, free light, prob shaded over free, region tinted."""
    from matplotlib import colormaps

    f = np.asarray(free, dtype=bool)
    if f.ndim != 2 or f.size == 0:
        raise CprpnError(f"free map must be a non-empty 2-D array, got shape {f.shape}")
    img = np.empty(f.shape + (3,), dtype=np.float64)
    img[:] = OBSTACLE_RGB
    img[f] = FREE_RGB
    if prob is not None:
        p = np.clip(np.nan_to_num(_mask("prob", prob, f.shape).astype(float)), 0.0, 1.0)
        shade = colormaps[cmap](p)[..., :3]
        img[f] = (1 - PROB_ALPHA) * img[f] + PROB_ALPHA * shade[f]
    if region is not None:
        r = _mask("region", region, f.shape).astype(bool)
        img[r] = (1 - REGION_ALPHA) * img[r] + REGION_ALPHA * np.asarray(REGION_RGB)
    return img


def render(out_path: str | os.PathLike, free: np.ndarray, *, region: np.ndarray | None = None,
           prob: np.ndarray | None = None, path: np.ndarray | None = None,
           paths: dict[str, np.ndarray] | None = None, start=None, goal=None,
           title: str | None = None, scale: float | None = None, cmap: str = "viridis") -> Path:
    """Draw a map and its overlays to ``out_path`` (format from the suffix: .png, .svg, .pdf...).

    ``scale`` is output pixels per map pixel; by default the longer side becomes
    ``TARGET_LONG_SIDE_PX`` px (so small maps are enlarged and 480 px maps drawn at 1.5x).
    Returns the written path.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    img = compose_rgb(free, region, prob, cmap)
    h, w = img.shape[:2]
    if scale is None:
        scale = TARGET_LONG_SIDE_PX / max(h, w)
    if not np.isfinite(scale) or scale <= 0:
        raise CprpnError(f"scale must be > 0, got {scale}")
    named: list[tuple[str | None, np.ndarray]] = []
    if path is not None:
        named.append((None, _as_path("path", path)))
    for k, p in (paths or {}).items():
        named.append((str(k), _as_path(f"path {k!r}", p)))

    top = 0.34 if title else 0.08          # inches for the title
    right = 0.85 if prob is not None else 0.08  # inches for the colour bar
    fig_w, fig_h = w * scale / DPI + 0.08 + right, h * scale / DPI + 0.08 + top
    fig = Figure(figsize=(fig_w, fig_h), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.08 / fig_w, 0.08 / fig_h, w * scale / DPI / fig_w, h * scale / DPI / fig_h))
    ax.imshow(img, interpolation="nearest", extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_axis_off()
    # Line and marker sizes follow the drawn map size, not the map's pixel count.
    side_in = max(h, w) * scale / DPI
    lw = float(np.clip(side_in * 0.5, 1.2, 4.0))
    ms = float(np.clip(side_in * 1.6, 5.0, 14.0))
    handles = []
    for j, (label, p) in enumerate(named):
        if len(p) == 0:
            continue
        colour = PATH_COLOURS[j % len(PATH_COLOURS)]
        (line,) = ax.plot(p[:, 0], p[:, 1], "-", color=colour, lw=lw, solid_capstyle="round",
                          solid_joinstyle="round", label=label or "path", zorder=3)
        handles.append(line)
    for pt, colour, label in ((start, START_RGB, "start"), (goal, GOAL_RGB, "goal")):
        if pt is None:
            continue
        xy = np.asarray(pt, dtype=float).reshape(-1)
        if xy.size != 2:
            raise CprpnError(f"{label} must be an (x, y) point, got {pt!r}")
        ax.plot([xy[0]], [xy[1]], "o", color=colour, ms=ms, mec="white", mew=max(1.0, lw * 0.5),
                zorder=4, clip_on=False)
    if len(handles) > 1 or any(label for label, _ in named):
        extra = [Line2D([], [], ls="", marker="o", color=c, mec="white", label=n)
                 for pt, c, n in ((start, START_RGB, "start"), (goal, GOAL_RGB, "goal")) if pt is not None]
        ax.legend(handles=handles + extra, loc="upper right", fontsize=8, framealpha=0.85)
    if prob is not None:
        from matplotlib import colormaps
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        cax = fig.add_axes(((0.08 + w * scale / DPI + 0.12) / fig_w, 0.08 / fig_h + 0.1 * h * scale / DPI / fig_h,
                            0.15 / fig_w, 0.8 * h * scale / DPI / fig_h))
        fig.colorbar(ScalarMappable(Normalize(0, 1), colormaps[cmap]), cax=cax, label="probability")
    if title:
        fig.text(0.5, 1 - 0.06 / fig_h, title, ha="center", va="top", fontsize=10)

    out = Path(out_path)
    fmt = out.suffix.lstrip(".").lower() or "png"
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            fig.savefig(f, format=fmt, dpi=DPI)
        os.replace(tmp, out)
    except ValueError as e:  # unknown format
        raise CprpnError(f"cannot write picture {out}: {e}") from None
    finally:
        tmp.unlink(missing_ok=True)
    return out
