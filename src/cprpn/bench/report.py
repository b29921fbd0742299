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
- length ratio: path length over the any-angle (Theta*) reference, successful paths only;
- validator %: successful paths the validator accepts (must be 100);
- memory: peak resident growth during one solve (``mem_mode`` says how it was measured).
"""
from __future__ import annotations

import csv
import io
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np

from cprpn.bench import paper
from cprpn.bench import suites as S
from cprpn.bench.runner import iter_result_lines, read_bench_json, region_file

LATENCY_BASELINES = ("mpt-rrtstar", "cprpn-rrtstar", "rrtstar-masked", "informed-rrtstar", "rrtstar",
                     "astar")
CSV_FIELDS = ("method", "problem", "suite", "expected", "status", "success", "correct", "valid",
              "valid_reason", "e2e_s", "total_s", "inference_s", "planner_s", "region_s", "rung",
              "in_region", "region_px", "planner_region_px", "length_px", "ref_length", "grid_length", "length_ratio",
              "mem_peak_mb", "mem_mode", "mem_build_mb", "shard", "pid")


# --------------------------------------------------------------------------------------------
# loading and summarising


def load_results(out: str | os.PathLike) -> list[dict]:
    """All records of a bench folder, one per (method, problem) (a later duplicate wins)."""
    seen: dict[tuple[str, str], dict] = {}
    for rec in iter_result_lines(Path(out)):
        seen[(rec["method"], rec["problem"])] = rec
    return list(seen.values())


def method_order(names, known: dict) -> list[str]:
    """Registry order first, then anything else (plug-ins, ablations) in first-seen order."""
    names = list(dict.fromkeys(names))
    reg = [n for n in known if n in names]
    return reg + [n for n in names if n not in reg]


def _stats(values) -> dict:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    if v.size == 0:
        return {"mean": None, "median": None, "p90": None, "p99": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)),
            "p90": float(np.percentile(v, 90)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def _pct(k: int, n: int) -> float | None:
    return 100.0 * k / n if n else None


def summarize(records: list[dict], methods_info: dict | None = None) -> list[dict]:
    """One summary row per (suite, method), in suite then method order."""
    methods_info = methods_info or {}
    suites = list(dict.fromkeys(r["suite"] for r in records))
    order = method_order([r["method"] for r in records], methods_info)
    rows = []
    for suite in suites:
        for m in order:
            rs = [r for r in records if r["suite"] == suite and r["method"] == m]
            if not rs:
                continue
            info = methods_info.get(m, {})
            reach = [r for r in rs if r["expected"] == S.PATH_EXPECTED]
            unreach = [r for r in rs if r["expected"] != S.PATH_EXPECTED]
            ok = [r for r in reach if r["correct"]]
            succ = [r for r in rs if r["success"]]
            checked = [r for r in succ if r["valid"] is not None]
            e2e = [r["e2e_s"] for r in reach if r["e2e_s"] is not None]
            t = _stats(e2e)
            tp = _stats([r["planner_s"] for r in reach if r["planner_s"] is not None])
            rungs: dict = {}
            for r in reach:
                if r["success"] and r["rung"] is not None:
                    rungs[r["rung"]] = rungs.get(r["rung"], 0) + 1
            uses_region = any(r.get("in_region") is not None for r in rs)
            in_region = sum(1 for r in reach if r.get("in_region"))
            regions = [r["region_px"] for r in reach if r["region_px"] is not None]
            ratios = _stats([r["length_ratio"] for r in reach if r["correct"]])
            mem = [r["mem_peak_mb"] for r in rs if r.get("mem_peak_mb") is not None]
            build = [r["mem_build_mb"] for r in rs if r.get("mem_build_mb") is not None]
            rows.append({
                "suite": suite, "method": m, "kind": info.get("kind", ""),
                "paper_row": info.get("paper_row"),
                "n": len(rs), "reachable": len(reach), "unreachable": len(unreach),
                "errors": sum(1 for r in rs if r["status"] == "error"),
                "timeouts": sum(1 for r in reach if r["status"] == "timeout"),
                "success_pct": _pct(len(ok), len(reach)),
                "in_region_pct": _pct(in_region, len(reach)) if uses_region else None,
                "rungs": " ".join(f"{k}:{v}" for k, v in sorted(rungs.items())),
                "nopath_correct": sum(1 for r in unreach if r["correct"]),
                "time_mean_s": t["mean"], "time_median_s": t["median"], "time_p90_s": t["p90"],
                "time_p99_s": t["p99"], "time_max_s": t["max"],
                "planner_mean_s": tp["mean"], "planner_median_s": tp["median"],
                "inference_mean_s": _stats([r["inference_s"] for r in reach
                                            if r["inference_s"] is not None])["mean"],
                "region_px_mean": float(np.mean(regions)) if regions else None,
                "ratio_mean": ratios["mean"], "ratio_median": ratios["median"], "ratio_max": ratios["max"],
                "valid_pct": _pct(sum(1 for r in checked if r["valid"]), len(checked)),
                "mem_peak_mb_max": max(mem) if mem else None,
                "mem_peak_mb_median": float(np.median(mem)) if mem else None,
                "mem_build_mb": max(build) if build else None,
                "mem_mode": next((r["mem_mode"] for r in rs if r.get("mem_mode")), None),
            })
    return rows


# --------------------------------------------------------------------------------------------
# formatting


def _f(v, digits: int = 2, dash: str = "–") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return dash
    if isinstance(v, float):
        return f"{v:,.{digits}f}"
    return str(v)


def _t(v) -> str:
    """Seconds with 3 significant digits."""
    if v is None:
        return "–"
    return f"{v:.3g}"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def csv_text(header: list[str], rows: list[list]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue()


TABLE1_HEADER = ["method", "paper row", "success % (ours)", "success % (paper)",
                 "time s mean (ours, e2e)", "time s median / p90 (ours)",
                 "planner-only s mean (ours)", "time s (paper)", "region px (ours)",
                 "region px (paper)", "length ratio (ours)", "validator % (ours)", "n"]


def table1(rows: list[dict], suite: str, skipped: dict | None = None,
           methods_info: dict | None = None) -> tuple[list[str], list[list]]:
    """Table I for ``suite``: our methods beside the paper's rows (paper rows not run are listed)."""
    skipped, methods_info = skipped or {}, methods_info or {}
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
    return TABLE1_HEADER, out


def _table1_ours(r: dict, prow) -> list:
    return [r["method"], prow.method if prow else "–", _f(r["success_pct"]),
            _f(prow.success_pct) if prow else "–", _t(r["time_mean_s"]),
            f"{_t(r['time_median_s'])} / {_t(r['time_p90_s'])}", _t(r["planner_mean_s"]),
            _f(prow.time_s) if prow else "–", _f(r["region_px_mean"], 0),
            _f(prow.region_px, 0) if prow else "–", _f(r["ratio_mean"], 3), _f(r["valid_pct"]),
            r["reachable"]]


SUITE_HEADER = ["method", "success %", "in-region %", "rungs (ok)", "no-path correct",
                "time s mean", "median", "p90", "p99", "max", "planner-only median",
                "region px", "length ratio mean / max", "validator %", "mem peak MB (max)",
                "build MB", "timeouts", "errors", "n"]


def suite_table(rows: list[dict], suite: str) -> tuple[list[str], list[list]]:
    out = []
    for r in rows:
        if r["suite"] != suite:
            continue
        nop = f"{r['nopath_correct']}/{r['unreachable']}" if r["unreachable"] else "–"
        out.append([r["method"], _f(r["success_pct"]), _f(r["in_region_pct"]), r["rungs"] or "–", nop,
                    _t(r["time_mean_s"]), _t(r["time_median_s"]), _t(r["time_p90_s"]),
                    _t(r["time_p99_s"]), _t(r["time_max_s"]), _t(r["planner_median_s"]),
                    _f(r["region_px_mean"], 0), f"{_f(r['ratio_mean'], 3)} / {_f(r['ratio_max'], 3)}",
                    _f(r["valid_pct"]), _f(r["mem_peak_mb_max"], 1), _f(r["mem_build_mb"], 1),
                    r["timeouts"], r["errors"], r["n"]])
    return SUITE_HEADER, out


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


# --------------------------------------------------------------------------------------------
# figures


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
            f = region_file(out, m, pid)
            rec = by_key.get((m, pid))
            if not f.is_file() or rec is None:
                continue
            with np.load(f) as z:
                region = None
                if "region_bits" in z:
                    shape = tuple(int(s) for s in z["region_shape"])
                    region = np.unpackbits(z["region_bits"], count=shape[0] * shape[1]).reshape(shape).astype(bool)
                path = z["path"]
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
            key = (p.suite, f"forest {p.source['density']} {p.source['size_px']} px, seeds "
                            f"{min(q.source['seed'] for q in problems.values() if q.suite == p.suite)}+")
        else:
            key = (p.suite, p.meta.get("map", Path(p.source["path"]).name))
        groups.setdefault(key, []).append(p)
    rows = []
    for (suite, name), ps in groups.items():
        rules = sorted({p.meta.get("rule", "seeded") for p in ps})
        rows.append([suite, name, len(ps), sum(1 for p in ps if not p.reachable), ", ".join(rules)])
    return rows


def _write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_report(out: str | os.PathLike) -> Path:
    """Render ``OUT/report/``: README.md, tables (md + csv), figures, merged raw results."""
    out = Path(out)
    meta = read_bench_json(out) or {}
    problems = {p.id: p for p in S.read_problems(out / "problems.jsonl")}
    records = load_results(out)
    rdir = out / "report"
    rdir.mkdir(parents=True, exist_ok=True)
    methods_info = meta.get("methods", {})
    order = method_order([r["method"] for r in records], methods_info)
    rows = summarize(records, methods_info)
    skipped = meta.get("skipped", {})

    # raw data, self-contained
    tmp = rdir / "results.jsonl.tmp"
    with open(tmp, "w") as f:
        for r in sorted(records, key=lambda r: (r["suite"], r["problem"], r["method"])):
            f.write(json.dumps(r) + "\n")
    os.replace(tmp, rdir / "results.jsonl")
    shutil.copyfile(out / "problems.jsonl", rdir / "problems.jsonl.tmp")
    os.replace(rdir / "problems.jsonl.tmp", rdir / "problems.jsonl")
    _write_text(rdir / "results.csv", csv_text(list(CSV_FIELDS), [[r.get(k) for k in CSV_FIELDS]
                                                                  for r in records]))
    sum_fields = list(rows[0]) if rows else ["suite", "method"]
    _write_text(rdir / "summary.csv", csv_text(sum_fields, [[r[k] for k in sum_fields] for r in rows]))

    suites = list(dict.fromkeys(p.suite for p in problems.values()))
    t1_suite = "dense" if "dense" in suites else (suites[0] if suites else "")
    h1, t1 = table1(rows, t1_suite, skipped, methods_info)
    _write_text(rdir / "table1.md", markdown_table(h1, t1))
    _write_text(rdir / "table1.csv", csv_text(h1, t1))
    h2, t2, t2_suite = table2(rows, methods_info)
    if t2:
        _write_text(rdir / "table2.md", markdown_table(h2, t2))
        _write_text(rdir / "table2.csv", csv_text(h2, t2))

    figs = _figures(out, rdir, records, rows, problems, order) if records else []

    md = [f"# cprpn benchmark report\n",
          f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} from `{out}`. "
          f"{len(problems)} problems: " +
          ", ".join(f"{s} {sum(1 for p in problems.values() if p.suite == s)}" for s in suites) +
          f"; {len(records)} (method, problem) results.\n"]
    shards = sorted({r["shard"] for r in records})
    if len(shards) == 1 and shards[0] != "0/1":
        md.append(f"**Partial**: these results are shard {shards[0]} only; merge the shards with "
                  "`cprpn bench merge` for the full picture.\n")
    missing = len(problems) * len(order) - len(records)
    if order and missing > 0:
        md.append(f"Not every method ran on every problem ({missing} pairs missing: suite-restricted "
                  "methods, shards or an interrupted run; `--resume` completes it).\n")
    if skipped:
        md.append("## Skipped methods\n")
        md += [f"- `{k}`: {v}" for k, v in skipped.items()]
        md.append("")
    md.append(f"## Table I ({t1_suite} suite) beside the paper\n")
    md.append("Ours: success = validator-checked path on reachable problems; time = end to end "
              "(inference included), mean over all reachable attempts; planner-only beside it. "
              "The paper's baseline times are planner-only (MPT's protocol), on other hardware "
              "(two RTX 3090s for the network).\n")
    md.append(markdown_table(h1, t1))
    for s in suites:
        h, t = suite_table(rows, s)
        if t:
            md.append(f"## Suite `{s}`\n")
            md.append(markdown_table(h, t))
    if t2:
        md.append(f"## Table II: ablations ({t2_suite} suite)\n")
        md.append("Connectivity accuracy = the predicted region joins start and goal (rung 0 of the "
                  "fallback ladder, path found inside the region).\n")
        md.append(markdown_table(h2, t2))
    if figs:
        md.append("## Figures\n")
        for caption, name in figs:
            md.append(f"**{caption}**\n\n![{caption}]({name})\n")
    md.append("## Problems\n")
    md.append(markdown_table(["suite", "map", "problems", "no path expected", "rules"],
                             _problem_rows(problems)))
    md.append("## Runs\n")
    run_rows = [[r.get("started", ""), " ".join(r.get("methods", [])), r.get("shard", ""),
                 r.get("workers", ""), _f(r.get("time_limit_s"), 1), r.get("weights") or "default",
                 _f(r.get("seconds"), 1), f"{r.get('host', {}).get('cpus', '?')} CPUs, "
                 f"{r.get('host', {}).get('machine', '')}",
                 " → ".join(_f(v) for v in r.get("loadavg_1min", []) or [])]
                for r in meta.get("runs", [])]
    md.append(markdown_table(["started", "methods", "shard", "workers", "time limit s", "weights",
                              "seconds", "host", "load avg (start → end)"], run_rows))
    md.append("A load average above the CPU count means other processes competed for the CPUs "
              "during the run, which inflates and scatters the times.\n")
    md.append(_PROTOCOL)
    if methods_info:
        md.append(markdown_table(["method", "kind", "region", "description"],
                                 [[k, v.get("kind", ""), v.get("region", ""), v.get("description", "")]
                                  for k, v in methods_info.items() if k in order]))
    _write_text(rdir / "README.md", "\n".join(md))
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
  `test-dense` / `test-sparse` seed ranges, disjoint from training.
- Files: `results.jsonl` (every record, with paths), `results.csv` (same without paths),
  `summary.csv` (every number above), `table1.*`, `table2.*`, `problems.jsonl`, `fig_*.png`.

"""
