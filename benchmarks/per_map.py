"""Per-map table of a real-map bench run: what the learned planner did on each map.

Issue 11 judges the model per map ("no map below 50 % in region"), so the suite table's averages
are not enough. Reads ``results.jsonl`` of one or more ``cprpn bench --suite real`` runs; the first
is the main one, the others add a rung-0 column each (e.g. the previous weights on the same
problems).

    python benchmarks/per_map.py out/bench-real --compare previous=out/bench-real-v3b \
        --out docs/bench-real/per_map.md
"""
from __future__ import annotations

import argparse
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from cprpn.fsutil import atomic_write


def _records(run: Path, method: str) -> list[dict]:
    rows = []
    for f in sorted((run / "results").glob("*.jsonl")):
        rows += [r for r in map(json.loads, f.read_text().splitlines()) if r["method"] == method]
    if not rows:
        raise SystemExit(f"{run}: no results of method {method!r}")
    return rows


def _map_of(problem_id: str) -> str:
    return "/".join(problem_id.split("/")[1:-1])  # real/<dir>/<map>/<pair> -> <dir>/<map>


def per_map(rows: list[dict]) -> dict[str, dict]:
    """map -> queries, reachable, in-region count, success count, e2e list, region px list,
    peak RSS list (the worker's whole resident peak during each solve, MB)."""
    out: dict[str, dict] = defaultdict(lambda: {"n": 0, "reach": 0, "r0": 0, "ok": 0, "e2e": [], "px": [],
                                                "rss": []})
    for r in rows:
        m = out[_map_of(r["problem"])]
        m["n"] += 1
        m["ok"] += bool(r["correct"])
        m["e2e"].append(r["e2e_s"])
        if r.get("mem_rss_peak_mb"):
            m["rss"].append(float(r["mem_rss_peak_mb"]))
        if r["expected"] == "path":
            m["reach"] += 1
            m["r0"] += bool(r["in_region"])
            if r.get("region_px"):
                m["px"].append(r["region_px"])
    return out


def table(main: dict[str, dict], compare: dict[str, dict[str, dict]]) -> str:
    head = ["map", "queries (reachable)", "in region (rung 0)"] + [f"rung 0: {k}" for k in compare] + \
        ["correct", "e2e median s", "e2e max s", "peak RSS MB (max)", "region px median"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    tot = defaultdict(int)
    for name in sorted(main):
        m = main[name]
        pct = lambda c, d: f"{c}/{d} ({100 * c / d:.0f} %)" if d else "–"  # noqa: E731
        row = [name, f"{m['n']} ({m['reach']})", pct(m["r0"], m["reach"])]
        for k, other in compare.items():
            o = other.get(name)
            row.append(pct(o["r0"], o["reach"]) if o else "–")
            tot[k] += o["r0"] if o else 0
        row += [f"{m['ok']}/{m['n']}", f"{np.median(m['e2e']):.3f}", f"{max(m['e2e']):.3f}",
                f"{max(m['rss']):,.0f}" if m["rss"] else "–", f"{np.median(m['px']):,.0f}" if m["px"] else "–"]
        lines.append("| " + " | ".join(row) + " |")
        tot["r0"] += m["r0"]
        tot["reach"] += m["reach"]
    r = tot["reach"]
    summary = [f"all maps", "", f"{tot['r0']}/{r} ({100 * tot['r0'] / r:.1f} %)"] + \
        [f"{tot[k]}/{r} ({100 * tot[k] / r:.1f} %)" for k in compare]
    summary += [""] * (len(head) - len(summary))
    lines.append("| " + " | ".join(summary) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a `cprpn bench --suite real` output folder")
    ap.add_argument("--compare", nargs="*", default=[], metavar="LABEL=DIR",
                    help="other runs on the same problems (rung 0 column each)")
    ap.add_argument("--method", default="cprpn")
    ap.add_argument("--out", type=Path, help="write the markdown here (default: print)")
    args = ap.parse_args()
    main_rows = per_map(_records(args.run, args.method))
    comp = {}
    for spec in args.compare:
        label, _, d = spec.partition("=")
        comp[label] = per_map(_records(Path(d), args.method))
    md = (f"# `{args.method}` on every real map (`{args.run}`)\n\n"
          "In region = the region planner's rung 0 (path found inside the raw predicted region).\n\n"
          + table(main_rows, comp))
    if args.out:
        atomic_write(args.out, md)
    print(md)


if __name__ == "__main__":
    main()
