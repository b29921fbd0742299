"""Per (suite, method) summaries of bench records: the numbers every table is made of.

Definitions are in :mod:`cprpn.bench.report`'s docstring; records come from
:func:`cprpn.bench.store.load_results`.
"""
from __future__ import annotations

import numpy as np

from cprpn.bench import suites as S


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


NO_SUCCESS = "no successful runs"  # the cell of a number that only successful runs define


def ref_label(n_exact: int, n_theta: int) -> str:
    """What a length ratio is measured against, truthfully: "optimum" only when every reference
    is the exact any-angle optimum; Theta* references are named as not optimal."""
    if n_theta == 0:
        return "optimum"
    if n_exact == 0:
        return "Theta* (not optimal)"
    return f"optimum ({n_exact} of {n_exact + n_theta}; others Theta*, not optimal)"


def row_ref_label(row: dict) -> str:
    """:func:`ref_label` of one summary row (rows from before ``ref_kind``: Theta*)."""
    return ref_label(int(row.get("ref_exact") or 0), int(row.get("ref_theta") or 0))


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
            ti = _stats([r["inference_s"] for r in reach if r["inference_s"] is not None])
            rungs: dict = {}
            for r in reach:
                if r["success"] and r["rung"] is not None:
                    rungs[r["rung"]] = rungs.get(r["rung"], 0) + 1
            uses_region = any(r.get("in_region") is not None for r in rs)
            in_region = sum(1 for r in reach if r.get("in_region"))
            regions = [r["region_px"] for r in reach if r["region_px"] is not None]
            ratios = _stats([r["length_ratio"] for r in reach if r["correct"]])
            kinds = [r.get("ref_kind") or S.REF_THETA for r in reach if r.get("ref_length") is not None]
            mem = [r["mem_peak_mb"] for r in rs if r.get("mem_peak_mb") is not None]
            rss = [r["mem_rss_peak_mb"] for r in rs if r.get("mem_rss_peak_mb") is not None]
            build = [r["mem_build_mb"] for r in rs if r.get("mem_build_mb") is not None]
            rows.append({
                "suite": suite, "method": m, "kind": info.get("kind", ""),
                "paper_row": info.get("paper_row"),
                "n": len(rs), "reachable": len(reach), "unreachable": len(unreach),
                "errors": sum(1 for r in rs if r["status"] == "error"),
                "timeouts": sum(1 for r in reach if r["status"] == "timeout"),
                "successes": len(ok),
                "success_pct": _pct(len(ok), len(reach)),
                "in_region_pct": _pct(in_region, len(reach)) if uses_region else None,
                "rungs": " ".join(f"{k}:{v}" for k, v in sorted(rungs.items())),
                "nopath_correct": sum(1 for r in unreach if r["correct"]),
                "time_mean_s": t["mean"], "time_median_s": t["median"], "time_p90_s": t["p90"],
                "time_p99_s": t["p99"], "time_max_s": t["max"],
                "planner_mean_s": tp["mean"], "planner_median_s": tp["median"],
                "inference_mean_s": ti["mean"], "inference_median_s": ti["median"],
                "region_px_mean": float(np.mean(regions)) if regions else None,
                "ratio_mean": ratios["mean"], "ratio_median": ratios["median"], "ratio_max": ratios["max"],
                "ref_exact": kinds.count(S.REF_EXACT), "ref_theta": kinds.count(S.REF_THETA),
                "valid_pct": _pct(sum(1 for r in checked if r["valid"]), len(checked)),
                "mem_peak_mb_max": max(mem) if mem else None,
                "mem_peak_mb_median": float(np.median(mem)) if mem else None,
                "mem_rss_peak_mb_max": max(rss) if rss else None,
                "mem_build_mb": max(build) if build else None,
                "mem_mode": next((r["mem_mode"] for r in rs if r.get("mem_mode")), None),
            })
    return rows


# --------------------------------------------------------------------------------------------
# formatting
