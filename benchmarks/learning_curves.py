"""Learning curves of the budgeted protocol (issue 21): metric vs training minutes, from the runs'
``curve.jsonl`` files (``cprpn train`` / ``cprpn train-baseline`` with ``--eval-at``).

Left panel: Table I's learned methods (UNet-RRT* and MPT-RRT*: in-mask success; MPNet:
neural-only success; CP-RPN full: rung 0). Right panel: Table II's variants (rung 0; the last
region size in the legend). Filled dots are the mark evaluations, a square the end evaluation;
hollow stars at 7 minutes are today's Table I / II numbers (7-minute budget, read from
``docs/results.md``; those were measured on the 50 test problems, the curves on 50 validation
problems). A number that cannot be found in results.md gets no star, and the script says so.

    python benchmarks/learning_curves.py                       # runs/budget/* -> docs/learning_curves.png
    python benchmarks/learning_curves.py --runs runs/budget --out /tmp/curves.png
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TODAY_MINUTES = 7.0

# run folder name -> legend label, per panel (the folder names benchmarks/train_equal_budget.sh uses)
TABLE1 = (("unet", "UNet-RRT* (in-mask success)"), ("mpt", "MPT-RRT* (in-mask success)"),
          ("mpnet", "MPNet (neural only)"), ("full", "CP-RPN full (rung 0)"))
TABLE2 = (("full", "full model"), ("no-losses", "w/o L_conn & L_topo"),
          ("no-dat", "w/o DAT & L_conn & L_topo"), ("no-deconv", "w/o deconvolution decoder"))
# where today's 7-minute number of each run sits in results.md: (table, row label prefix, column)
TODAY = {
    "table1": {"unet": ("unet-rrtstar", "success % (ours)"), "mpt": ("mpt-rrtstar (", "success % (ours)"),
               "mpnet": ("mpnet-neural", "success % (ours)"),
               "full": ("CP-RPN, equal budget", "in raw region % (ours)")},
    "table2": {"full": ("full model", "connectivity acc. % (ours)"),
               "no-losses": ("w/o L_conn & L_topo", "connectivity acc. % (ours)"),
               "no-dat": ("w/o DAT & L_conn & L_topo", "connectivity acc. % (ours)"),
               "no-deconv": ("w/o deconvolution decoder", "connectivity acc. % (ours)")},
}
_TABLE_HEADINGS = {"table1": "## Table I", "table2": "## Table II"}
COLOURS = {"unet": "#1c7ed6", "mpt": "#e8590c", "mpnet": "#0ca678", "full": "#7048e8",
           "no-losses": "#d6336c", "no-dat": "#f59f00", "no-deconv": "#495057"}


def read_curve(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _number(cell: str) -> float | None:
    text = cell.replace("*", "").replace(",", "").strip()
    try:
        return float(text)
    except ValueError:
        return None


def markdown_table(text: str, heading: str) -> list[dict[str, str]]:
    """The first table after ``heading`` (a '## ' line) as rows of header -> cell."""
    lines = text.splitlines()
    try:
        start = next(i for i, line in enumerate(lines) if line.startswith(heading))
    except StopIteration:
        return []
    rows: list[list[str]] = []
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if line.lstrip().startswith("|"):
            rows.append(_cells(line))
        elif rows:
            break
    if len(rows) < 2:
        return []
    header = rows[0]
    return [dict(zip(header, r)) for r in rows[2:] if not set("".join(r)) <= set("-: ")]


def todays_points(results_md: Path) -> tuple[dict[str, dict[str, float]], list[str]]:
    """{panel: {run: value}} of today's 7-minute tables, and what could not be found."""
    text = results_md.read_text(encoding="utf-8") if results_md.is_file() else ""
    found: dict[str, dict[str, float]] = {"table1": {}, "table2": {}}
    missing = []
    for table, wanted in TODAY.items():
        rows = markdown_table(text, _TABLE_HEADINGS[table])
        for run, (prefix, column) in wanted.items():
            first = next((r for r in rows if next(iter(r.values()), "").replace("*", "").startswith(prefix)), None)
            value = _number(first.get(column, "")) if first else None
            if value is None:
                missing.append(f"{table} {run}: no {column!r} in a row starting {prefix!r} of {results_md}")
            else:
                found[table][run] = value
    return found, missing


def _panel(ax, runs_dir: Path, members, today: dict[str, float], title: str, region: bool) -> list[str]:
    notes = []
    for run, label in members:
        recs = read_curve(runs_dir / run / "curve.jsonl")
        colour = COLOURS.get(run)
        if not recs:
            notes.append(f"{run}: no curve at {runs_dir / run / 'curve.jsonl'}")
        else:
            recs = sorted(recs, key=lambda r: r["minutes"])
            xs, ys = [r["minutes"] for r in recs], [r["value"] for r in recs]
            last = recs[-1]
            extra = ""
            if region and (last.get("metrics") or {}).get("region_px_mean") is not None:
                extra = f", region {last['metrics']['region_px_mean']:,.0f} px"
            line, = ax.plot(xs, ys, "-", color=colour, lw=1.8,
                            label=f"{label}: {last['value']:g} % at {last['minutes']:.0f} min{extra}")
            colour = line.get_color()
            marks = [(r["minutes"], r["value"]) for r in recs if r.get("kind") == "mark"]
            ends = [(r["minutes"], r["value"]) for r in recs if r.get("kind") != "mark"]
            if marks:
                ax.plot(*zip(*marks), "o", color=colour, ms=5)
            if ends:
                ax.plot(*zip(*ends), "s", color=colour, ms=6)
        if run in today:
            ax.plot([TODAY_MINUTES], [today[run]], "*", ms=13, mfc="none", mec=colour or "k", mew=1.5)
    ax.plot([], [], "*", ms=11, mfc="none", mec="k", mew=1.2,
            label=f"today's table ({TODAY_MINUTES:g} min budget, test problems)")
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("training minutes (evaluation excluded)")
    ax.set_ylabel("success %")
    ax.set_ylim(-3, 103)
    ax.set_xlim(left=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    return notes


def draw(runs_dir: Path, results_md: Path, out: Path) -> list[str]:
    """Draw the figure; returns the notes (missing curves, missing 7-minute numbers)."""
    from matplotlib.figure import Figure

    from cprpn.fsutil import atomic_path

    today, notes = todays_points(results_md)
    fig = Figure(figsize=(12, 4.8), dpi=100)
    a1, a2 = fig.subplots(1, 2)
    notes += _panel(a1, runs_dir, TABLE1, today["table1"],
                    "Table I: learned methods, metric on 50 validation problems", region=False)
    notes += _panel(a2, runs_dir, TABLE2, today["table2"],
                    "Table II: CP-RPN variants, rung 0 (in-region success)", region=True)
    fig.tight_layout()
    with atomic_path(out) as tmp:
        fig.savefig(tmp)
    return notes


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", default="runs/budget",
                    help="folder holding the runs unet, mpt, mpnet, full, no-losses, no-dat, no-deconv")
    ap.add_argument("--results", default=str(ROOT / "docs" / "results.md"),
                    help="where today's 7-minute Table I / II numbers are read")
    ap.add_argument("--out", default=str(ROOT / "docs" / "learning_curves.png"))
    args = ap.parse_args(argv)
    notes = draw(Path(args.runs), Path(args.results), Path(args.out))
    for n in notes:
        print(f"note: {n}", file=sys.stderr)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
