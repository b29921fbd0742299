"""Summaries, Table I / Table II and the self-contained report folder of a bench run.

Everything here is computed from the per-problem records (``OUT/results/*.jsonl``) and the problem
list, so anyone can recompute any number from ``report/results.jsonl`` + ``report/problems.jsonl``.

Definitions (per suite and method):
- success %: reachable problems solved with a path the independent validator accepts, over all
  reachable problems (errors and timeouts count as failures);
- in-region %: reachable problems solved inside the region the method was given or predicted:
  rung 0 of the fallback ladder for region planners ("connectivity accuracy" in Table II), any
  success for masked sampling planners (they never leave their mask);
- no-path correct: unreachable problems (Moving AI rows of length 0) answered NO_PATH;
- time: end to end (``e2e_s``: problem -> path, inference included) over all reachable attempts;
  planner-only = e2e minus network inference;
- region px: mean pixels of ``region & free`` (the region a confined planner can search; the
  planner's own count, ``planner_region_px``, where the harness does not see the region);
- length ratio: path length over the problem's any-angle reference, successful paths only: the
  exact optimum (visibility graph) where affordable, else Lazy Theta* (``ref_kind``); every
  header says which ("vs optimum", "vs Theta* (not optimal)" or how many of each), and a method
  without a successful run says so instead of a number;
- validator %: successful paths the validator accepts (must be 100);
- memory: peak resident growth during one solve (``mem_mode`` says how it was measured) and the
  process's whole resident peak during it (``mem_rss_peak_mb``: what a machine must hold);
- scaling (the ``large-SIZE`` suites): the same per (method, map side), with each method's median
  over A*'s median on the same problems;
- contention: the median of each (suite, method) in folders run with ``--contention N`` beside the
  quiet folder's (``write_report(out, compare=[...])``; the folders must hold the same problems).
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from cprpn.bench import paper
from cprpn.bench import suites as S
from cprpn.bench.record import TABLE_FIELDS
from cprpn.bench.report_scaling import (SCALING_BASELINE, SCALING_FIGURE_METHODS, contention_table, large_sizes,
                                        scaling_table)
from cprpn.bench.summary import NO_SUCCESS, method_order, ref_label, row_ref_label, summarize
from cprpn.bench.tables import _f, _t, csv_text, markdown_table
from cprpn.bench.store import (contention_level, load_region, load_results,
                               problems_file, read_bench_json, region_file, report_dir, write_records)
from cprpn.fsutil import atomic_path, atomic_write

LATENCY_BASELINES = ("mpt-rrtstar", "cprpn-rrtstar", "rrtstar-masked", "informed-rrtstar", "rrtstar",
                     "astar")
CSV_FIELDS = TABLE_FIELDS  # results.csv columns: every record field but the path and info


TABLE1_HEADER = ["method", "paper row", "success % (ours)", "success % (paper)",
                 "time s mean (ours, e2e)", "time s median / p90 (ours)",
                 "planner-only s mean (ours)", "time s (paper)", "region px (ours)",
                 "region px (paper)", "length ratio vs {ref} (ours)", "validator % (ours)", "n"]


def suite_ref_label(problems: dict, suites: str | list[str]) -> str:
    """What the length ratios of ``suites`` are over: their reachable problems' references."""
    names = {suites} if isinstance(suites, str) else set(suites)
    kinds = [p.ref_kind for p in problems.values() if p.suite in names and p.reachable]
    return ref_label(kinds.count(S.REF_EXACT), len(kinds) - kinds.count(S.REF_EXACT))


def _ratio_cell(r: dict, text: str) -> str:
    """``text``, or "no successful runs" where no reachable problem was solved."""
    return NO_SUCCESS if r["reachable"] and not r.get("successes") else text


def table1(rows: list[dict], suite: str, skipped: dict | None = None,
           methods_info: dict | None = None, ref: str | None = None) -> tuple[list[str], list[list]]:
    """Table I for ``suite``: our methods beside the paper's rows (paper rows not run are listed).
    ``ref`` names the length ratio's reference (default: from the rows' reference counts)."""
    skipped, methods_info = skipped or {}, methods_info or {}
    mine_rows = [r for r in rows if r["suite"] == suite]
    if ref is None:
        ref = row_ref_label(max(mine_rows, key=lambda r: r["reachable"])) if mine_rows else "reference"
    header = [h.format(ref=ref) for h in TABLE1_HEADER]
    ours = [r for r in rows if r["suite"] == suite and not r["method"].startswith("ablation:")]
    out: list[list] = []
    used = set()
    for prow in paper.TABLE1:
        mine = [r for r in ours if r["paper_row"] == prow.method]
        if not mine:
            why = next((f"{k} skipped: {v}" for k, v in skipped.items()
                        if methods_info.get(k, {}).get("paper_row") == prow.method), "not run")
            out.append([f"({why})", prow.method, "–", _f(prow.success_pct), "–", "–", "–",
                        _f(prow.time_s), "–", _f(prow.region_px, 0), "–", "–", 0])
        for r in mine:
            used.add(r["method"])
            out.append(_table1_ours(r, prow))
    for r in ours:
        if r["method"] not in used:
            out.append(_table1_ours(r, None))
    return header, out


def _table1_ours(r: dict, prow) -> list:
    return [r["method"], prow.method if prow else "–", _f(r["success_pct"]),
            _f(prow.success_pct) if prow else "–", _t(r["time_mean_s"]),
            f"{_t(r['time_median_s'])} / {_t(r['time_p90_s'])}", _t(r["planner_mean_s"]),
            _f(prow.time_s) if prow else "–", _f(r["region_px_mean"], 0),
            _f(prow.region_px, 0) if prow else "–", _ratio_cell(r, _f(r["ratio_mean"], 3)),
            _f(r["valid_pct"]), r["reachable"]]


SUITE_HEADER = ["method", "success %", "in-region %", "rungs (ok)", "no-path correct",
                "time s mean", "median", "p90", "p99", "max", "planner-only median",
                "region px", "length ratio vs {ref} mean / max", "validator %", "mem peak MB (max)",
                "build MB", "timeouts", "errors", "n"]


def suite_table(rows: list[dict], suite: str, ref: str | None = None) -> tuple[list[str], list[list]]:
    """The per-suite table; ``ref`` names the length ratio's reference (default: from the rows)."""
    mine = [r for r in rows if r["suite"] == suite]
    if ref is None:
        ref = row_ref_label(max(mine, key=lambda r: r["reachable"])) if mine else "reference"
    out = []
    for r in rows:
        if r["suite"] != suite:
            continue
        nop = f"{r['nopath_correct']}/{r['unreachable']}" if r["unreachable"] else "–"
        out.append([r["method"], _f(r["success_pct"]), _f(r["in_region_pct"]), r["rungs"] or "–", nop,
                    _t(r["time_mean_s"]), _t(r["time_median_s"]), _t(r["time_p90_s"]),
                    _t(r["time_p99_s"]), _t(r["time_max_s"]), _t(r["planner_median_s"]),
                    _f(r["region_px_mean"], 0),
                    _ratio_cell(r, f"{_f(r['ratio_mean'], 3)} / {_f(r['ratio_max'], 3)}"),
                    _f(r["valid_pct"]), _f(r["mem_peak_mb_max"], 1), _f(r["mem_build_mb"], 1),
                    r["timeouts"], r["errors"], r["n"]])
    return [h.format(ref=ref) for h in SUITE_HEADER], out


TABLE2_HEADER = ["variant", "checkpoint", "connectivity acc. % (ours)", "acc. % (paper)",
                 "time s mean (ours)", "time s (paper)", "success % (ours)", "n"]


def table2(rows: list[dict], methods_info: dict) -> tuple[list[str], list[list], str | None]:
    """Table II from the ``ablation:NAME`` methods (+ "cprpn" as the full model)."""
    abl = [r for r in rows if r["method"].startswith("ablation:")]
    if not abl:
        return TABLE2_HEADER, [], None
    suite = abl[0]["suite"]
    out = []
    for r in [x for x in rows if x["suite"] == suite and x["method"] == "cprpn"] + \
             [x for x in abl if x["suite"] == suite]:
        key = "full" if r["method"] == "cprpn" else r["method"].split(":", 1)[1]
        prow = paper.table2_row(key)
        ckpt = methods_info.get(r["method"], {}).get("weights") or "default (shipped)"
        out.append([key if prow is None else f"{key} ({prow.variant})", Path(str(ckpt)).name,
                    _f(r["in_region_pct"]), _f(prow.accuracy_pct) if prow else "–",
                    _t(r["time_mean_s"]), _f(prow.time_s) if prow else "–",
                    _f(r["success_pct"]), r["reachable"]])
    return TABLE2_HEADER, out, suite


def _figures(out: Path, rdir: Path, records: list[dict], rows: list[dict], problems: dict,
             order: list[str]) -> list[tuple[str, str]]:
    from cprpn.bench import plots

    figs = []
    suites = list(dict.fromkeys(r["suite"] for r in records))
    for suite in suites:
        rs = [r for r in records if r["suite"] == suite and r["expected"] == S.PATH_EXPECTED
              and r["e2e_s"] is not None]
        times: dict[str, dict[str, float]] = {}
        for m in order:
            t = {r["problem"]: r["e2e_s"] for r in rs if r["method"] == m}
            if t:
                times[m] = t
        if not times:
            continue
        base = next((b for b in LATENCY_BASELINES if b in times), next(iter(times)))
        f = plots.latency_sorted(times, base, rdir / f"fig_latency_{suite}.png",
                                 f"{suite}: time per problem, sorted by {base}")
        figs.append((f"{suite}: latency sorted by {base}'s difficulty", f.name))
        f = plots.time_violin({m: list(t.values()) for m, t in times.items()},
                              rdir / f"fig_violin_{suite}.png", f"{suite}: time distribution")
        figs.append((f"{suite}: time distribution (log scale)", f.name))
        f = _examples(out, rdir, suite, records, problems, order)
        if f is not None:
            figs.append((f"{suite}: qualitative examples (region tinted, path orange)", f.name))
    sizes = large_sizes(problems)
    if sizes:
        series: dict[str, list[tuple[int, float, float]]] = {}
        by = {(r["suite"], r["method"]): r for r in rows}
        for m in [m for m in order if m in SCALING_FIGURE_METHODS]:
            pts = [(sizes[s], by[(s, m)]["time_median_s"], by[(s, m)]["time_p90_s"])
                   for s in sorted(sizes, key=sizes.get)
                   if (s, m) in by and by[(s, m)]["time_median_s"] is not None]
            if pts:
                series[m] = pts
        if series:
            from cprpn.maps.forest import RESOLUTION_M

            f = plots.scaling_loglog(series, rdir / "fig_scaling.png", RESOLUTION_M)
            figs.append(("large maps: end-to-end time vs map side (median, p90 dashed; log-log)", f.name))
    if {"dense", "sparse"} <= set(suites):
        vals: dict[str, dict[str, dict]] = {}
        for r in rows:
            if r["suite"] in ("dense", "sparse"):
                vals.setdefault(r["method"], {})[r["suite"]] = {"time_s": r["time_mean_s"],
                                                                "region_px": r["region_px_mean"]}
        f = plots.sparse_dense_bars(vals, rdir / "fig_sparse_dense.png")
        figs.append(("sparse vs dense: mean time and region size", f.name))
    return figs


def _examples(out: Path, rdir: Path, suite: str, records: list[dict], problems: dict,
              order: list[str]):
    from cprpn.bench import plots

    by_key = {(r["method"], r["problem"]): r for r in records}
    ids = [pid for pid, p in problems.items() if p.suite == suite and
           any(region_file(out, m, pid).is_file() for m in order)]
    if not ids:
        return None
    rows = []
    for pid in ids[:3]:
        p = problems[pid]
        cells = {}
        for m in order:
            saved = load_region(out, m, pid)
            rec = by_key.get((m, pid))
            if saved is None or rec is None:
                continue
            region, path = saved
            ratio = rec.get("length_ratio")
            note = rec["status"] + (f", x{ratio:.3f}" if ratio else "") + \
                (f", {rec['e2e_s']:.3g} s" if rec.get("e2e_s") is not None else "")
            cells[m] = {"region": region, "path": path, "note": note}
        rows.append({"label": pid, "free": S.problem_free(p), "start": p.start, "goal": p.goal,
                     "cells": cells})
    methods = [m for m in order if any(m in r["cells"] for r in rows)]
    return plots.examples_grid(rows, methods, rdir / f"fig_examples_{suite}.png", f"{suite}: examples")


# --------------------------------------------------------------------------------------------
# the report folder


def _problem_rows(problems: dict) -> list[list]:
    """Problems per suite and map (forest suites: one line per suite)."""
    groups: dict[tuple[str, str], list] = {}
    for p in problems.values():
        if p.source["kind"] == "forest":
            scale = " (training scale)" if p.large else ""
            key = (p.suite, f"forest {p.source['density']} {p.source['size_px']} px{scale}, seeds "
                            f"{min(q.source['seed'] for q in problems.values() if q.suite == p.suite)}+")
        elif p.source["kind"] == "family":
            first = min(q.source["seed"] for q in problems.values() if q.suite == p.suite)
            key = (p.suite, f"family {p.source['family']} {p.source['size_px']} px, seeds {first}+")
        else:
            key = (p.suite, p.meta.get("map", Path(p.source["path"]).name))
        groups.setdefault(key, []).append(p)
    rows = []
    for (suite, name), ps in groups.items():
        rules = sorted({p.meta.get("rule", "seeded") for p in ps})
        kinds = [p.ref_kind for p in ps if p.reachable]
        rows.append([suite, name, len(ps), sum(1 for p in ps if not p.reachable), ", ".join(rules),
                     ref_label(kinds.count(S.REF_EXACT), len(kinds) - kinds.count(S.REF_EXACT))
                     if kinds else "–"])
    return rows


def _reference_note(problems: dict, suites: list[str]) -> str:
    """One paragraph: what every length ratio of the report is over."""
    reach = [p for p in problems.values() if p.reachable]
    exact = sum(1 for p in reach if p.ref_kind == S.REF_EXACT)
    return ("**Length ratios** are over each problem's any-angle reference: the exact optimum "
            "(A* on the obstacle-corner visibility graph, `cprpn.search.visibility`) for "
            f"{exact} of {len(reach)} reachable problems; "
            + ("none falls back. " if exact == len(reach) else
               f"the other {len(reach) - exact} use Lazy Theta* (the exact search ran past its "
               "budget, or they were stored before the exact reference), an upper bound, not the "
               "optimum: a ratio below 1 can occur there and is not a ratio to the optimum. ")
            + "Each table's header names its reference.\n")


def write_report(out: str | os.PathLike, compare: list[str | os.PathLike] = ()) -> Path:
    """Render ``OUT/report/``: README.md, tables (md + csv), figures, merged raw results.

    ``compare``: other folders on the same problems run at another contention level (``cprpn
    bench --contention N``); their medians appear beside this folder's (``contention.md``).
    """
    out = Path(out)
    meta = read_bench_json(out) or {}
    problems = {p.id: p for p in S.read_problems(problems_file(out))}
    records = load_results(out)
    for r in records:  # records from before ref_kind: their problem says (Theta*, for old ones)
        if "ref_kind" not in r and r["problem"] in problems:
            r["ref_kind"] = problems[r["problem"]].ref_kind
    rdir = report_dir(out)
    rdir.mkdir(parents=True, exist_ok=True)
    methods_info = meta.get("methods", {})
    order = method_order([r["method"] for r in records], methods_info)
    rows = summarize(records, methods_info)
    skipped = meta.get("skipped", {})

    # raw data, self-contained
    write_records(rdir / "results.jsonl",
                  sorted(records, key=lambda r: (r["suite"], r["problem"], r["method"])))
    with atomic_path(rdir / "problems.jsonl") as tmp:
        shutil.copyfile(problems_file(out), tmp)
    atomic_write(rdir / "results.csv", csv_text(list(CSV_FIELDS), [[r.get(k) for k in CSV_FIELDS]
                                                                   for r in records]))
    sum_fields = list(rows[0]) if rows else ["suite", "method"]
    atomic_write(rdir / "summary.csv", csv_text(sum_fields, [[r[k] for k in sum_fields] for r in rows]))

    suites = list(dict.fromkeys(p.suite for p in problems.values()))
    sizes = large_sizes(problems)
    # Table I is the paper's 480 px protocol: not the large maps, not the procedural families
    t1_suites = [s for s in suites if s not in sizes and not s.startswith(S.FAMILY_PREFIX)]
    t1_suite = "dense" if "dense" in t1_suites else (t1_suites[0] if t1_suites else None)
    h1, t1 = (table1(rows, t1_suite, skipped, methods_info, suite_ref_label(problems, t1_suite))
              if t1_suite else (TABLE1_HEADER, []))
    if t1_suite:
        atomic_write(rdir / "table1.md", markdown_table(h1, t1))
        atomic_write(rdir / "table1.csv", csv_text(h1, t1))
    hs, ts = scaling_table(rows, sizes, order, suite_ref_label(problems, list(sizes)))
    if ts:
        atomic_write(rdir / "scaling.md", markdown_table(hs, ts))
        atomic_write(rdir / "scaling.csv", csv_text(hs, ts))
    hc, tc = contention_table(out, list(compare)) if compare else ([], [])
    if tc:
        atomic_write(rdir / "contention.md", markdown_table(hc, tc))
        atomic_write(rdir / "contention.csv", csv_text(hc, tc))
    h2, t2, t2_suite = table2(rows, methods_info)
    if t2:
        atomic_write(rdir / "table2.md", markdown_table(h2, t2))
        atomic_write(rdir / "table2.csv", csv_text(h2, t2))

    figs = _figures(out, rdir, records, rows, problems, order) if records else []

    md = [f"# cprpn benchmark report\n",
          f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} from `{out}`. "
          f"{len(problems)} problems: " +
          ", ".join(f"{s} {sum(1 for p in problems.values() if p.suite == s)}" for s in suites) +
          f"; {len(records)} (method, problem) results.\n"]
    shards = sorted({r["shard"] for r in records})
    level = contention_level(meta)
    if level:
        md.append(f"**Contention**: measured beside {level} busy process(es) started by the bench "
                  "(`--contention`), one core each.\n")
    if len(shards) == 1 and shards[0] != "0/1":
        md.append(f"**Partial**: these results are shard {shards[0]} only; merge the shards with "
                  "`cprpn bench merge` for the full picture.\n")
    missing = len(problems) * len(order) - len(records)
    if order and missing > 0:
        md.append(f"Not every method ran on every problem ({missing} pairs missing: suite-restricted "
                  "methods, shards or an interrupted run; `--resume` completes it).\n")
    md.append(_reference_note(problems, suites))
    if skipped:
        md.append("## Skipped methods\n")
        md += [f"- `{k}`: {v}" for k, v in skipped.items()]
        md.append("")
    if t1_suite:
        md.append(f"## Table I ({t1_suite} suite) beside the paper\n")
        md.append("Ours: success = validator-checked path on reachable problems; time = end to end "
                  "(inference included), mean over all reachable attempts; planner-only beside it. "
                  "The paper's baseline times are planner-only (MPT's protocol), on other hardware "
                  "(two RTX 3090s for the network).\n")
        md.append(markdown_table(h1, t1))
    if ts:
        md.append("## Scaling: large forests at the training scale\n")
        md.append("Forest maps with the 480 px maps' obstacles and obstacle density (0.05 m/px), "
                  "start and goal at least half the side apart; length ratio over the any-angle "
                  "reference the header names. Times end to end (median and p90 over the problems of a "
                  f"size); `median / {SCALING_BASELINE} median` < 1 means faster than exact "
                  "8-connected A* on the same problems. Peak RSS = the worker process's whole "
                  "resident peak during a solve (each method in its own process); solve growth "
                  "= the part the solve added.\n")
        md.append(markdown_table(hs, ts))
        if "fig_scaling.png" in {name for _, name in figs}:
            md.append("![end-to-end time vs map side](fig_scaling.png)\n")
    if tc:
        md.append("## Quiet vs contention\n")
        md.append("The same problems run in separate folders beside different numbers of busy "
                  "processes (`cprpn bench --contention N`), end-to-end time per suite and method.\n")
        md.append(markdown_table(hc, tc))
    for s in suites:
        h, t = suite_table(rows, s, suite_ref_label(problems, s))
        if t:
            md.append(f"## Suite `{s}`\n")
            md.append(markdown_table(h, t))
    if t2:
        md.append(f"## Table II: ablations ({t2_suite} suite)\n")
        md.append("Connectivity accuracy = the predicted region joins start and goal (rung 0 of the "
                  "fallback ladder, path found inside the region).\n")
        md.append(markdown_table(h2, t2))
    other_figs = [(c, n) for c, n in figs if n != "fig_scaling.png"]  # drawn in its section
    if other_figs:
        md.append("## Figures\n")
        for caption, name in other_figs:
            md.append(f"**{caption}**\n\n![{caption}]({name})\n")
    md.append("## Problems\n")
    md.append(markdown_table(["suite", "map", "problems", "no path expected", "rules",
                              "any-angle reference"], _problem_rows(problems)))
    md.append("## Runs\n")
    run_rows = [[r.get("started", ""), " ".join(r.get("methods", [])), r.get("shard", ""),
                 r.get("workers", ""), _f(r.get("time_limit_s"), 1), r.get("weights") or "default",
                 _f(r.get("seconds"), 1), f"{r.get('host', {}).get('cpus', '?')} CPUs, "
                 f"{r.get('host', {}).get('machine', '')}",
                 " → ".join(_f(v) for v in r.get("loadavg_1min", []) or []),
                 r.get("contention", 0) or "–"]
                for r in meta.get("runs", [])]
    md.append(markdown_table(["started", "methods", "shard", "workers", "time limit s", "weights",
                              "seconds", "host", "load avg (start → end)", "busy processes"],
                             run_rows))
    md.append("A load average above the CPU count means other processes competed for the CPUs "
              "during the run, which inflates and scatters the times.\n")
    md.append(_PROTOCOL)
    if methods_info:
        md.append(markdown_table(["method", "kind", "region", "description"],
                                 [[k, v.get("kind", ""), v.get("region", ""), v.get("description", "")]
                                  for k, v in methods_info.items() if k in order]))
    atomic_write(rdir / "README.md", "\n".join(md))
    return rdir


_PROTOCOL = """## Protocol and files

- Every method sees the same problems (`problems.jsonl`); a worker builds each planner once
  (the network loads once), runs one untimed warm-up solve, then times each problem.
- Time: wall clock from the problem to the path (`e2e_s`), network inference included;
  `planner_s` = e2e minus inference. The oracle methods get the ground-truth corridor for free
  (not timed; its build time is `region_s`). Sampling planners (OMPL) stop at 1.05 x the
  any-angle reference length or the time limit, whichever comes first (MPT's protocol).
- Validator: every returned path is checked by `cprpn.planning.validate.validate_path`
  (exact supercover segment test, exact endpoints), independent of the planners' own checks.
- Memory: `mem_peak_mb` is the peak resident-set growth during one solve (kernel high-water
  mark reset before the call) or, where unavailable, the `ru_maxrss` growth since the planner
  was built; `mem_mode` in `results.csv` says which. `build MB` = resident growth of building
  the planner in its worker, first imports of its modules (torch, OMPL, numba code) included.
- Problems: see `cprpn.bench.suites` for the seeded rules; dense/sparse use the held-out
  `test-dense` / `test-sparse` seed ranges, disjoint from training; the `family-NAME` suites
  use the `test-dense` range in each procedural family (training uses `train`).
- Files: `results.jsonl` (every record, with paths), `results.csv` (same without paths),
  `summary.csv` (every number above), `table1.*`, `table2.*`, `problems.jsonl`, `fig_*.png`.

"""
