"""The scaling table (large-map suites) and the quiet-vs-contention table of a bench report."""
from __future__ import annotations

from pathlib import Path

from cprpn.bench.store import contention_level, is_bench_folder, load_results, read_bench_json
from cprpn.bench.summary import NO_SUCCESS, summarize
from cprpn.bench.tables import _f, _t
from cprpn.errors import ConfigError
from cprpn.maps.forest import RESOLUTION_M

SCALING_BASELINE = "astar"  # the scaling table's "x A*" column divides by this method's median
SCALING_FIGURE_METHODS = ("cprpn", "astar", "anyangle", "informed-rrtstar")


SCALING_HEADER = ["method", "map side px", "map side m", "success %", "e2e s median", "e2e s p90",
                  f"median / {SCALING_BASELINE} median", "planner-only s median",
                  "inference s median", "peak RSS MB (max)", "solve growth MB (max)",
                  "length ratio vs {ref} mean / max", "errors", "n"]


def large_sizes(problems: dict) -> dict[str, int]:
    """``{suite: map side px}`` of the large suites among ``problems`` (id -> suites.BenchQuery)."""
    return {p.suite: int(p.source["size_px"]) for p in problems.values() if p.large}


def scaling_table(rows: list[dict], sizes: dict[str, int], order: list[str],
                  ref: str = "any-angle reference") -> tuple[list[str], list[list]]:
    """The scaling table: one row per method x map side of the large suites (sides ascending);
    ``ref`` names the length ratio's reference."""
    by = {(r["suite"], r["method"]): r for r in rows}
    out = []
    for m in order:
        for suite in sorted(sizes, key=sizes.get):
            r = by.get((suite, m))
            if r is None:
                continue
            base = by.get((suite, SCALING_BASELINE), {}).get("time_median_s")
            rel = r["time_median_s"] / base if base and r["time_median_s"] is not None else None
            out.append([m, sizes[suite], _f(sizes[suite] * RESOLUTION_M, 1), _f(r["success_pct"]),
                        _t(r["time_median_s"]), _t(r["time_p90_s"]), _f(rel, 3),
                        _t(r["planner_median_s"]), _t(r["inference_median_s"]),
                        _f(r["mem_rss_peak_mb_max"], 0), _f(r["mem_peak_mb_max"], 0),
                        NO_SUCCESS if r["reachable"] and not r.get("successes")
                        else f"{_f(r['ratio_mean'], 3)} / {_f(r['ratio_max'], 3)}", r["errors"],
                        r["reachable"]])
    return [h.format(ref=ref) for h in SCALING_HEADER], out


def _level_label(level: int) -> str:
    return "quiet" if level == 0 else f"{level} busy"


def contention_table(base: Path, others: list[Path]) -> tuple[list[str], list[list]]:
    """Median (and p90) end-to-end time per (suite, method) of ``base`` beside each of
    ``others``, which must hold the same problems (same problems.jsonl hash).

    Folders are ordered by their contention level (``bench.json``), the lowest first; each
    later folder's median also appears as a multiple of the first one's.
    """
    folders = [Path(base)] + [Path(d) for d in others]
    metas = []
    for d in folders:
        if not is_bench_folder(d):
            raise ConfigError(f"--compare {d}: not a bench folder (no bench.json / problems.jsonl)")
        metas.append(read_bench_json(d))
    if any(m.get("problems_sha") != metas[0].get("problems_sha") for m in metas):
        raise ConfigError("--compare needs folders with the same problems (same suites, --n, "
                          "--sizes and seeds)")
    ranked = sorted(zip(folders, metas), key=lambda fm: contention_level(fm[1]))
    labels = []
    for d, m in ranked:
        label = _level_label(contention_level(m))
        labels.append(label if sum(contention_level(x) == contention_level(m) for _, x in ranked) == 1
                      else f"{label}, {d.name}")
    summaries = [{(r["suite"], r["method"]): r
                  for r in summarize(load_results(d), m.get("methods", {}))} for d, m in ranked]
    keys = list(dict.fromkeys(k for s in summaries for k in s))
    header = ["suite", "method"]
    for j, label in enumerate(labels):
        header += [f"median s ({label})", f"p90 s ({label})"]
        if j:
            header.append(f"median x ({label} / {labels[0]})")
    out = []
    for key in keys:
        row = list(key)
        first = summaries[0].get(key, {}).get("time_median_s")
        for j, summ in enumerate(summaries):
            r = summ.get(key, {})
            row += [_t(r.get("time_median_s")), _t(r.get("time_p90_s"))]
            if j:
                med = r.get("time_median_s")
                row.append(_f(med / first, 2) if med is not None and first else "–")
        out.append(row)
    return header, out


# --------------------------------------------------------------------------------------------
# figures
