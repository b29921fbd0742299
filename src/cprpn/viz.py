"""Every picture cprpn draws (algorithms never plot; they return data and this module draws it).

``render`` draws one map with any of: a region (an outline, plus a translucent fill when no
probability is shown), a probability map (free space shaded from the free colour, so improbable
space looks free, to a deep violet, with a colour bar), one or several paths (thick polylines),
start (green disc) and goal (red disc), a scale bar in metres (given the resolution) and a title.
A legend below the map names every mark, so the picture reads without the console output.
Obstacles are dark, free space light. Matplotlib's Agg canvas is used directly (no pyplot, no
display, no global state), and the file is written through ``cprpn.fsutil.atomic_path``.
Pixel centres sit at integer coordinates, so a path in (x, y) pixel points lands on its pixels.

A picture costs what its output pixels cost, not what the map's do: the map and its layers are
area-averaged (OpenCV ``INTER_AREA``) down to the drawn size before any colour is computed, so a
6000 x 6000 map is drawn from a 720 x 720 raster (one uint8 copy of a layer at a time at the
map's size, never an RGB float image of it).

The colours below are the one palette of the CLI pictures; ``COLOURS`` gives them as CSS hex
strings for other viewers (the HTTP viewer) to mirror.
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
PROB_RGB = (0.37, 0.24, 0.77)  # probability 1; probability 0 is the free colour
REGION_EDGE_RGB = (0.05, 0.35, 0.85)
LEGEND_STRIP_IN = 0.36  # inches below the map for the legend
PATH_COLOURS = ("#e8590c", "#7048e8", "#0ca678", "#d6336c", "#1c7ed6", "#f59f00", "#495057")
START_RGB = "#2f9e44"
GOAL_RGB = "#e03131"
FOOTPRINT_RGB = "#495057"  # kinematic plans: the footprint along the path
CUSP_RGB = "#f08c00"       # ... and its direction changes
TARGET_LONG_SIDE_PX = 720  # default picture size: the map's longer side is drawn this many px
MAX_DRAWN_SIDE_PX = 1600   # the raster drawn never has more pixels than this along its longer side
CROP_PAD_FRACTION = 0.03   # crop=True keeps this much of the view's longer side around what is shown
DPI = 100


def _css(colour) -> str:
    """A colour of this module ("#rrggbb" or an (r, g, b) tuple in [0, 1]) as "#rrggbb"."""
    if isinstance(colour, str):
        return colour
    return "#" + "".join(f"{round(255 * c):02x}" for c in colour)


# The palette as CSS colours, for viewers that draw what the CLI pictures draw (the HTTP
# viewer): probability 0 is the free colour, 1 is "probability"; alphas are fractions.
COLOURS: dict[str, object] = {
    "obstacle": _css(OBSTACLE_RGB), "free": _css(FREE_RGB),
    "probability": _css(PROB_RGB), "probability_alpha": PROB_ALPHA,
    "region": _css(REGION_RGB), "region_alpha": REGION_ALPHA, "region_edge": _css(REGION_EDGE_RGB),
    "paths": [_css(c) for c in PATH_COLOURS], "start": _css(START_RGB), "goal": _css(GOAL_RGB),
}

Window = tuple[int, int, int, int]  # rows r0:r1, columns c0:c1 of the map that are drawn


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


def _free(free) -> np.ndarray:
    f = np.asarray(free, dtype=bool)
    if f.ndim != 2 or f.size == 0:
        raise CprpnError(f"free map must be a non-empty 2-D array, got shape {f.shape}")
    return f


def prob_colormap(cmap: str | None = None):
    """The probability colours: ``cmap`` by name, or (None) a ramp from the free colour at 0 to
    PROB_RGB at 1, so that low probability never looks like something other than free space."""
    from matplotlib import colormaps
    from matplotlib.colors import LinearSegmentedColormap

    if cmap is not None:
        return colormaps[cmap]
    return LinearSegmentedColormap.from_list("cprpn_prob", [FREE_RGB, PROB_RGB])


def drawn_size(window: Window, scale: float) -> tuple[int, int]:
    """(rows, cols) of the raster drawn for ``window`` at ``scale`` output px per map px: the
    window itself when it is not larger than the output, else the output's pixel size (at most
    MAX_DRAWN_SIDE_PX along the longer side)."""
    vh, vw = window[1] - window[0], window[3] - window[2]
    k = min(1.0, scale, MAX_DRAWN_SIDE_PX / max(vh, vw))
    return max(1, round(vh * k)), max(1, round(vw * k))


def _fraction(mask: np.ndarray, window: Window, size: tuple[int, int]) -> np.ndarray:
    """Share of True cells of ``mask[window]`` under each drawn pixel, float32 of ``size``."""
    r0, r1, c0, c1 = window
    m = mask[r0:r1, c0:c1]
    if m.shape == size:
        return m.astype(np.float32)
    import cv2

    grey = m.astype(np.uint8)  # the one map-sized copy, freed on return
    grey *= 255
    return cv2.resize(grey, (size[1], size[0]), interpolation=cv2.INTER_AREA).astype(np.float32) / 255


def _values(a: np.ndarray, window: Window, size: tuple[int, int]) -> np.ndarray:
    """``a[window]`` area-averaged to ``size`` (float32), NaN as 0, clipped to [0, 1]."""
    r0, r1, c0, c1 = window
    v = np.asarray(a)[r0:r1, c0:c1]
    v = v if v.dtype == np.float32 else v.astype(np.float32)
    if v.shape != size:
        import cv2

        v = cv2.resize(v, (size[1], size[0]), interpolation=cv2.INTER_AREA)
    return np.clip(np.nan_to_num(v), 0.0, 1.0)


def compose_rgb(free: np.ndarray, region: np.ndarray | None = None,
                prob: np.ndarray | None = None, cmap: str | None = None, *,
                window: Window | None = None, size: tuple[int, int] | None = None) -> np.ndarray:
    """(h, w, 3) float32 image: obstacles dark, free light, prob shaded over free, region tinted
    (the tint only without ``prob``; render outlines the region in either case).

    ``window`` (rows r0:r1, cols c0:c1; default the whole map) is drawn at ``size`` (default its
    own): each drawn pixel mixes the colours by the share of its map cells that are free / in the
    region, so a large map is coloured at the picture's size, not at its own.
    """
    f = _free(free)
    window = window or (0, f.shape[0], 0, f.shape[1])
    size = size or (window[1] - window[0], window[3] - window[2])
    ff = _fraction(f, window, size)[..., None]
    img = (1 - ff) * np.asarray(OBSTACLE_RGB, np.float32) + ff * np.asarray(FREE_RGB, np.float32)
    if prob is not None:
        p = _values(_mask("prob", prob, f.shape), window, size)
        shade = prob_colormap(cmap)(p)[..., :3].astype(np.float32)
        img = img + ff * PROB_ALPHA * (shade - np.asarray(FREE_RGB, np.float32))
    if region is not None and prob is None:
        rf = _fraction(_mask("region", region, f.shape).astype(bool, copy=False), window, size)
        a = (REGION_ALPHA * rf)[..., None]
        img = (1 - a) * img + a * np.asarray(REGION_RGB, np.float32)
    return img.astype(np.float32, copy=False)


def crop_window(free: np.ndarray, points: list[np.ndarray]) -> Window:
    """The part of the map worth drawing: the bounding box of its free cells and of ``points``
    ((N, 2) x, y arrays), padded by CROP_PAD_FRACTION; the whole map when nothing is free.
    A ROS map is mostly unknown margin around the mapped area; this drops it."""
    f = _free(free)
    h, w = f.shape
    rows, cols = np.flatnonzero(f.any(axis=1)), np.flatnonzero(f.any(axis=0))
    if not len(rows):
        return 0, h, 0, w
    r0, r1, c0, c1 = float(rows[0]), float(rows[-1]), float(cols[0]), float(cols[-1])
    for p in points:
        if len(p):
            c0, c1 = min(c0, p[:, 0].min()), max(c1, p[:, 0].max())
            r0, r1 = min(r0, p[:, 1].min()), max(r1, p[:, 1].max())
    pad = max(2.0, CROP_PAD_FRACTION * max(r1 - r0, c1 - c0))
    return (max(0, int(np.floor(r0 - pad))), min(h, int(np.ceil(r1 + pad)) + 1),
            max(0, int(np.floor(c0 - pad))), min(w, int(np.ceil(c1 + pad)) + 1))


def render(out_path: str | os.PathLike, free: np.ndarray, *, region: np.ndarray | None = None,
           prob: np.ndarray | None = None, path: np.ndarray | None = None,
           paths: dict[str, np.ndarray] | None = None, start=None, goal=None,
           title: str | None = None, scale: float | None = None, cmap: str | None = None,
           resolution: float | None = None, crop: bool = False, poses: np.ndarray | None = None,
           robot=None) -> Path:
    """Draw a map and its overlays to ``out_path`` (format from the suffix: .png, .svg, .pdf...).

    A kinematic plan: ``poses`` (N, 4) [x, y, θ, direction] and its ``robot`` draw the footprint
    along the path (about one per footprint length) and mark the cusps; start and goal may then be
    poses (x, y, θ), drawn with their heading.

    ``scale`` is output pixels per map pixel; by default the longer side becomes
    ``TARGET_LONG_SIDE_PX`` px (so small maps are enlarged and 480 px maps drawn at 1.5x).
    ``resolution`` (metres per pixel) adds a scale bar. ``crop`` draws only the map's free part
    and the marks (see :func:`crop_window`) instead of the whole image. Returns the written path.
    """
    from cprpn.fsutil import atomic_path

    fig, crowded = _figure(free, region, prob, path, paths, start, goal, title, scale, cmap,
                           resolution, crop, poses, robot, strips=1)
    if crowded:  # a narrow map: the legend gets a strip of its own below the scale bar
        fig, _ = _figure(free, region, prob, path, paths, start, goal, title, scale, cmap,
                         resolution, crop, poses, robot, strips=2)
    out = Path(out_path)
    fmt = out.suffix.lstrip(".").lower() or "png"
    try:
        with atomic_path(out) as tmp:  # parent folders created; never a half-written picture
            fig.savefig(tmp, format=fmt, dpi=DPI)
    except ValueError as e:  # unknown format
        raise CprpnError(f"cannot write picture {out}: {e}") from None
    return out


def _figure(free, region, prob, path, paths, start, goal, title, scale, cmap, resolution, crop,
            poses, robot, strips: int):
    """The figure of :func:`render` with ``strips`` legend strips below the map (1: legend and
    scale bar side by side; 2: the scale bar above the legend), and whether they collide."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    f = _free(free)
    h, w = f.shape
    if region is not None:
        region = _mask("region", region, f.shape).astype(bool, copy=False)
    if prob is not None:
        prob = _mask("prob", prob, f.shape)
    named: list[tuple[str | None, np.ndarray]] = []
    if path is not None:
        named.append((None, _as_path("path", path)))
    for k, p in (paths or {}).items():
        named.append((str(k), _as_path(f"path {k!r}", p)))
    marks = []
    for pt, label in ((start, "start"), (goal, "goal")):
        if pt is not None:
            xy = np.asarray(pt, dtype=float).reshape(-1)
            if xy.size not in (2, 3):
                raise CprpnError(f"{label} must be an (x, y) point or (x, y, θ) pose, got {pt!r}")
            marks.append(xy[:2].reshape(1, 2))
    window = crop_window(f, [p for _, p in named] + marks) if crop else (0, h, 0, w)
    r0, r1, c0, c1 = window
    vh, vw = r1 - r0, c1 - c0
    if scale is None:
        scale = TARGET_LONG_SIDE_PX / max(vh, vw)
    if not np.isfinite(scale) or scale <= 0:
        raise CprpnError(f"scale must be > 0, got {scale}")
    size = drawn_size(window, scale)
    img = compose_rgb(f, region, prob, cmap, window=window, size=size)

    top = 0.34 if title else 0.08          # inches for the title
    right = 0.85 if prob is not None else 0.08  # inches for the colour bar
    bottom = 0.08 + strips * LEGEND_STRIP_IN  # inches for the legend (and scale bar)
    fig_w, fig_h = vw * scale / DPI + 0.08 + right, vh * scale / DPI + bottom + top
    fig = Figure(figsize=(fig_w, fig_h), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0.08 / fig_w, bottom / fig_h, vw * scale / DPI / fig_w, vh * scale / DPI / fig_h))
    # axes coordinates stay map pixels whatever raster is drawn: paths need no rescaling
    extent = (c0 - 0.5, c1 - 0.5, r1 - 0.5, r0 - 0.5)
    ax.imshow(img, interpolation="nearest", extent=extent)
    ax.set_xlim(c0 - 0.5, c1 - 0.5)
    ax.set_ylim(r1 - 0.5, r0 - 0.5)
    ax.set_axis_off()
    # Line and marker sizes follow the drawn map size, not the map's pixel count.
    side_in = max(vh, vw) * scale / DPI
    lw = float(np.clip(side_in * 0.5, 1.2, 4.0))
    ms = float(np.clip(side_in * 1.6, 5.0, 14.0))
    handles = []
    if region is not None:  # outline of region ∩ free, closed along the border too
        inside = np.logical_and(region, f)
        count = int(np.count_nonzero(inside))
        if count:
            share = np.pad(_fraction(inside, window, size), 1)
            del inside
            ys = r0 - 0.5 + (np.arange(-1, size[0] + 1) + 0.5) * (vh / size[0])
            xs = c0 - 0.5 + (np.arange(-1, size[1] + 1) + 0.5) * (vw / size[1])
            ax.contour(xs, ys, share, levels=[0.5], colors=[REGION_EDGE_RGB],
                       linewidths=max(1.0, lw * 0.45), zorder=2)
        handles.append(Line2D([], [], color=REGION_EDGE_RGB, lw=max(1.0, lw * 0.45),
                              label=f"region ({count:,} px)"))
    for j, (label, p) in enumerate(named):
        if len(p) == 0:
            continue
        colour = PATH_COLOURS[j % len(PATH_COLOURS)]
        (line,) = ax.plot(p[:, 0], p[:, 1], "-", color=colour, lw=lw, solid_capstyle="round",
                          solid_joinstyle="round", label=label or "path", zorder=3)
        handles.append(line)
    if poses is not None and robot is not None and len(poses):
        handles += _draw_footprints(ax, np.asarray(poses, dtype=float), robot, resolution or 0.05, lw, ms)
    for pt, colour in ((start, START_RGB), (goal, GOAL_RGB)):
        if pt is not None:
            xy = np.asarray(pt, dtype=float).reshape(-1)
            ax.plot([xy[0]], [xy[1]], "o", color=colour, ms=ms, mec="white", mew=max(1.0, lw * 0.5),
                    zorder=4, clip_on=False)
            if xy.size == 3:  # the heading, one footprint-ish length long
                from cprpn.kinematics.robot import step_px

                ux, uy = step_px(xy[2])
                d = max(3.0, 0.04 * max(vh, vw))
                ax.annotate("", (xy[0] + d * ux, xy[1] + d * uy), (xy[0], xy[1]), zorder=5,
                            arrowprops={"arrowstyle": "->", "color": colour, "lw": max(1.0, lw * 0.6)})
    extra = [Line2D([], [], ls="", marker="o", color=c, mec="white", label=n)
             for pt, c, n in ((start, START_RGB, "start"), (goal, GOAL_RGB, "goal")) if pt is not None]
    map_right = (0.08 + vw * scale / DPI) / fig_w
    legend = bar_label = None
    if handles or extra:  # below the map, right-aligned: it never hides part of the map
        legend = fig.legend(handles=handles + extra, loc="lower right", ncol=len(handles) + len(extra),
                            fontsize=8, frameon=False, bbox_to_anchor=(map_right, 0.0),
                            handletextpad=0.4, columnspacing=1.2, borderaxespad=0.3)
    if resolution is not None:  # below the map, left
        bar_label = _scale_bar(fig, fig_w, fig_h, vw, float(resolution), scale, strips - 1)
    if prob is not None:
        from matplotlib.cm import ScalarMappable
        from matplotlib.colors import Normalize

        map_w_in, map_h_in = vw * scale / DPI, vh * scale / DPI
        cax = fig.add_axes(((0.08 + map_w_in + 0.12) / fig_w, (bottom + 0.1 * map_h_in) / fig_h,
                            0.15 / fig_w, 0.8 * map_h_in / fig_h))
        fig.colorbar(ScalarMappable(Normalize(0, 1), prob_colormap(cmap)), cax=cax,
                     label="corridor probability")
    if title:
        fig.text(0.5, 1 - 0.06 / fig_h, title, ha="center", va="top", fontsize=10)

    crowded = False
    if strips == 1 and legend is not None and bar_label is not None:
        renderer = fig.canvas.get_renderer()
        crowded = legend.get_window_extent(renderer).x0 < bar_label.get_window_extent(renderer).x1 + 4
    return fig, crowded


def _draw_footprints(ax, poses: np.ndarray, robot, resolution: float, lw: float, ms: float) -> list:
    """Footprint outlines along ``poses`` (about one per footprint length, and the last) and
    the cusps; returns the legend handles."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Polygon

    fp = robot.footprint
    extent = (fp.length_m if fp.kind == "rectangle" else 2 * fp.radius_m) / resolution
    travel = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poses[:, :2], axis=0).T))])
    every = max(extent, 1.0)
    picks = sorted(set(np.searchsorted(travel, np.arange(0.0, travel[-1], every)).tolist()) | {len(poses) - 1})
    for i in picks:
        x, y, th = poses[i, :3]
        if fp.kind == "rectangle":
            patch = Polygon(fp.polygon_px(x, y, th, resolution), closed=True)
        else:
            patch = Circle((x, y), fp.radius_m / resolution)
        patch.set(fill=False, edgecolor=FOOTPRINT_RGB, lw=max(0.6, lw * 0.3), zorder=3.5)
        ax.add_patch(patch)
    handles = [Line2D([], [], color=FOOTPRINT_RGB, lw=max(0.6, lw * 0.3), label="footprint")]
    cusps = np.flatnonzero(np.diff(poses[:, 3]) != 0)
    if len(cusps):
        ax.plot(poses[cusps, 0], poses[cusps, 1], "X", color=CUSP_RGB, ms=ms * 0.8, mec="white",
                zorder=4.5)
        handles.append(Line2D([], [], ls="", marker="X", color=CUSP_RGB, mec="white",
                              label=f"cusp ({len(cusps)})"))
    return handles


def _nice_length(target: float) -> float:
    """The largest of 1, 2, 5 x 10^k not above ``target`` (> 0)."""
    k = 10.0 ** np.floor(np.log10(target))
    return float(max(m * k for m in (1, 2, 5) if m * k <= target))


def _scale_bar(fig, fig_w: float, fig_h: float, w: int, resolution: float, scale: float,
               strip: int = 0):
    """A bar of a round number of metres (at most a fifth of the map's width) under the map's
    left edge, labelled, in legend strip ``strip`` (0: the lowest); returns the label."""
    from matplotlib.lines import Line2D

    if not np.isfinite(resolution) or resolution <= 0:
        raise CprpnError(f"resolution must be > 0 metres per pixel, got {resolution}")
    metres = _nice_length(0.2 * w * resolution)
    length_in = metres / resolution * scale / DPI
    x0, y = 0.08 + 0.05, 0.08 + (strip + 0.5) * LEGEND_STRIP_IN - 0.06
    fig.add_artist(Line2D([x0 / fig_w, (x0 + length_in) / fig_w], [y / fig_h, y / fig_h],
                          color="black", lw=3, solid_capstyle="butt"))
    return fig.text((x0 + length_in + 0.08) / fig_w, y / fig_h, f"{metres:g} m", ha="left",
                    va="center", fontsize=8)


def plot_curves(history: list[dict], path: str | os.PathLike) -> Path:
    """A training run's curves as one PNG: training losses (log-window means) and validation
    loss, connectivity / IoU and mean region size against the step.

    ``history`` holds the trainer's records (``kind`` "train" or "val", see cprpn.train.metrics).
    Returns the written path.
    """
    from matplotlib.figure import Figure

    from cprpn.fsutil import atomic_path

    tr = [r for r in history if r["kind"] == "train"]
    va = [r for r in history if r["kind"] == "val"]
    fig = Figure(figsize=(11, 7), dpi=90)
    axes = fig.subplots(2, 2)
    ax = axes[0][0]
    for key in ("loss", "ce", "conn"):
        pts = [(r["step"], r[key]) for r in tr if r.get(key) is not None]
        if pts:
            ax.plot(*zip(*pts), label=key)
    pts = [(r["step"], r["topo"]) for r in tr if r.get("topo") is not None]
    if pts:
        ax.plot(*zip(*pts), label="topo", alpha=0.7)
    ax.set_title("training loss (window means)")
    ax = axes[0][1]
    for key in ("val_loss", "val_ce"):
        pts = [(r["step"], r[key]) for r in va]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=key)
    ax.set_title("validation loss")
    ax = axes[1][0]
    for key, lab in (("val_conn", "connectivity acc."), ("val_iou", "IoU")):
        pts = [(r["step"], r[key]) for r in va]
        if pts:
            ax.plot(*zip(*pts), marker="o", label=lab)
    ax.set_ylim(0, 1)
    ax.set_title("validation connectivity / IoU")
    ax = axes[1][1]
    pts = [(r["step"], r["val_region_px"]) for r in va]
    if pts:
        ax.plot(*zip(*pts), marker="o")
    ax.set_title("validation mean region (px)")
    for ax in axes.flat:
        ax.set_xlabel("step")
    for ax in (axes[0][0], axes[0][1], axes[1][0]):
        if ax.get_legend_handles_labels()[1]:
            ax.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.08, top=0.95, wspace=0.2, hspace=0.35)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return Path(path)
