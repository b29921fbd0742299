"""The bench report's figures (matplotlib, Agg canvas, no global pyplot state; small PNGs).

Each function takes plain data (the report module prepares it from the per-problem records) and
writes one PNG, returning its path:

- :func:`latency_sorted`: time per problem, problems sorted by a baseline's time (log y), the
  paper's "complexity decoupling" figure;
- :func:`time_violin`: time distributions per method on a log scale (the paper's stability figure);
- :func:`sparse_dense_bars`: mean time and mean region size per method, sparse beside dense;
- :func:`examples_grid`: map, region and path of a few problems, one column per method;
- :func:`scaling_loglog`: end-to-end time vs map side per method, log-log (the large suite).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from cprpn.fsutil import atomic_path

DPI = 100
COLOURS = ("#1c7ed6", "#e8590c", "#2f9e44", "#7048e8", "#d6336c", "#f59f00", "#0ca678",
           "#495057", "#845ef7", "#e64980")


def _figure(w_in: float, h_in: float):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w_in, h_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _log_scale(ax, axis: str, values) -> bool:
    """Put ``axis`` ("x" or "y") on a log scale when ``values`` hold a positive finite number;
    else leave it linear (a log axis with nothing positive raises at layout time: a method
    without one successful run must not break the report)."""
    v = np.asarray([np.nan if x is None else x for x in values], dtype=float)
    if not (np.isfinite(v) & (v > 0)).any():
        return False
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    return True


def _save(fig, out: str | os.PathLike) -> Path:
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    return out


def latency_sorted(times: dict[str, dict[str, float]], baseline: str, out: str | os.PathLike,
                   title: str = "") -> Path:
    """``times[method][problem] = seconds``; x = problems sorted by ``baseline``'s time (log y)."""
    base = times[baseline]
    order = sorted(base, key=lambda p: base[p])
    fig = _figure(6.4, 3.4)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(order))
    names = [baseline] + [m for m in times if m != baseline]
    drawn = []
    for j, m in enumerate(names):
        y = np.array([times[m].get(p, np.nan) for p in order], dtype=float)
        y[~(y > 0)] = np.nan  # a zero or missing time has no place on the log axis
        drawn += list(y)
        ax.plot(x, y, "-" if len(order) > 20 else "o-", color=COLOURS[j % len(COLOURS)], lw=1.2,
                ms=3, label=m + (" (sort key)" if m == baseline else ""))
    _log_scale(ax, "y", drawn)
    ax.set_xlabel(f"problems, sorted by {baseline} time")
    ax.set_ylabel("time (s), end to end")
    ax.set_title(title or "latency vs difficulty", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, ncols=2 if len(names) > 4 else 1)
    fig.tight_layout()
    return _save(fig, out)


def time_violin(times: dict[str, list[float]], out: str | os.PathLike, title: str = "") -> Path:
    """Violins of log10(time) per method, labelled in seconds (the paper's stability figure)."""
    names = [m for m, t in times.items() if len([v for v in t if v > 0]) > 0]
    data = [np.log10([v for v in times[m] if v > 0]) for m in names]
    fig = _figure(max(4.0, 0.9 * len(names) + 1.5), 3.4)
    ax = fig.add_subplot(1, 1, 1)
    if names:
        # a violin needs spread; a single value (or identical ones) is drawn as a point
        spread = [d for d in data if len(d) > 1 and np.ptp(d) > 0]
        pos = [i + 1 for i, d in enumerate(data) if len(d) > 1 and np.ptp(d) > 0]
        if spread:
            parts = ax.violinplot(spread, positions=pos, showmedians=True, widths=0.8)
            for j, body in enumerate(parts["bodies"]):
                body.set_facecolor(COLOURS[(pos[j] - 1) % len(COLOURS)])
                body.set_alpha(0.5)
        for i, d in enumerate(data):
            ax.plot(np.full(len(d), i + 1.0), d, ".", color="#343a40", ms=2, alpha=0.6)
        lo = math.floor(min(d.min() for d in data))
        hi = math.ceil(max(d.max() for d in data))
        ticks = list(range(lo, max(hi, lo + 1) + 1))
        ax.set_yticks(ticks, [f"$10^{{{t}}}$" for t in ticks])
        ax.set_xticks(range(1, len(names) + 1), names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("time (s), log scale")
    ax.set_title(title or "time distribution", fontsize=10)
    ax.grid(True, axis="y", alpha=0.25)
    fig.tight_layout()
    return _save(fig, out)


def sparse_dense_bars(values: dict[str, dict[str, dict[str, float]]], out: str | os.PathLike) -> Path:
    """``values[method][suite] = {"time_s": .., "region_px": ..}`` for suites dense and sparse."""
    methods = list(values)
    suites = ["sparse", "dense"]
    fig = _figure(max(6.0, 1.2 * len(methods) + 2), 3.2)
    x = np.arange(len(methods))
    width = 0.38
    for k, (key, label) in enumerate((("time_s", "mean time (s)"), ("region_px", "mean region (px)"))):
        ax = fig.add_subplot(1, 2, k + 1)
        drawn = []
        for j, s in enumerate(suites):
            y = [values[m].get(s, {}).get(key) for m in methods]
            y = [np.nan if v is None or (key == "time_s" and not v > 0) else v for v in y]
            drawn += y
            ax.bar(x + (j - 0.5) * width, y, width, label=s, color=COLOURS[j])
        for i, m in enumerate(methods):
            if all(values[m].get(s, {}).get(key) is None for s in suites):
                ax.annotate("no successful runs" if key == "time_s" else "no region", (x[i], 0.03),
                            xycoords=("data", "axes fraction"), rotation=90, fontsize=6,
                            ha="center", va="bottom", color="#495057")
        ax.set_xticks(x, methods, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(label)
        if key == "time_s":
            _log_scale(ax, "y", drawn)
        ax.grid(True, axis="y", alpha=0.25)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle("sparse vs dense", fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def examples_grid(rows: list[dict], methods: list[str], out: str | os.PathLike,
                  title: str = "") -> Path:
    """Qualitative examples: one row per problem, one column per method.

    ``rows[i] = {"label", "free", "start", "goal", "cells": {method: {"region", "path", "note"}}}``.
    """
    from cprpn.viz import GOAL_RGB, START_RGB, compose_rgb

    n_r, n_c = len(rows), len(methods)
    h, w = rows[0]["free"].shape if rows else (1, 1)
    cell_in = 1.9
    aspect = h / w
    fig = _figure(max(2.5, cell_in * n_c), max(1.5, cell_in * aspect * n_r + 0.6))
    for i, row in enumerate(rows):
        for j, m in enumerate(methods):
            ax = fig.add_subplot(n_r, n_c, i * n_c + j + 1)
            cell = row["cells"].get(m) or {}
            free = row["free"]
            img = compose_rgb(free, cell.get("region"))
            fh, fw = free.shape
            ax.imshow(img, interpolation="nearest", extent=(-0.5, fw - 0.5, fh - 0.5, -0.5))
            p = np.asarray(cell.get("path", []), dtype=float).reshape(-1, 2)
            if len(p):
                ax.plot(p[:, 0], p[:, 1], "-", color="#e8590c", lw=1.3)
            for pt, c in ((row["start"], START_RGB), (row["goal"], GOAL_RGB)):
                ax.plot([pt[0]], [pt[1]], "o", color=c, ms=4, mec="white", mew=0.6)
            ax.set_xlim(-0.5, fw - 0.5)
            ax.set_ylim(fh - 0.5, -0.5)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(m, fontsize=8)
            if j == 0:
                ax.set_ylabel(row["label"], fontsize=7)
            if cell.get("note"):
                ax.set_xlabel(cell["note"], fontsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def scaling_loglog(series: dict[str, list[tuple[int, float, float | None]]],
                   out: str | os.PathLike, resolution_m: float) -> Path:
    """``series[method] = [(map side px, median s, p90 s or None), ...]``: log-log, one line per
    method (median solid, p90 dashed), ticks at the measured sides labelled in px and metres.

    A slope of 2 on this figure is cost proportional to the map area; a flat line is cost
    independent of the map size.
    """
    fig = _figure(5.6, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    sides: set[int] = set()
    drawn: list = []
    for j, (m, pts) in enumerate(series.items()):
        pts = sorted(pts)
        x = np.array([p[0] for p in pts], dtype=float)
        colour = COLOURS[j % len(COLOURS)]
        ax.plot(x, [p[1] for p in pts], "o-", color=colour, lw=1.6, ms=4, label=m)
        drawn += [p[1] for p in pts]
        p90 = [np.nan if p[2] is None else p[2] for p in pts]
        ax.plot(x, p90, "--", color=colour, lw=0.9, alpha=0.7)
        sides |= {int(v) for v in x}
    _log_scale(ax, "x", list(sides))
    _log_scale(ax, "y", drawn)
    ticks = sorted(sides)
    ax.set_xticks(ticks, [f"{t}\n{t * resolution_m:g} m" for t in ticks], fontsize=8)
    from matplotlib.ticker import NullLocator

    ax.xaxis.set_minor_locator(NullLocator())
    ax.set_xlabel(f"map side (px at {resolution_m:g} m/px)")
    ax.set_ylabel("time (s), end to end")
    ax.set_title("time vs map side (median; p90 dashed)", fontsize=10)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out)
