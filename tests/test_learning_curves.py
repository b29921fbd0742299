"""benchmarks/learning_curves.py draws the protocol's curves from curve.jsonl files (here fake
ones) with today's 7-minute numbers read from a results page; benchmarks/train_equal_budget.sh
parses."""
from __future__ import annotations

import importlib.util
import json
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

RESULTS = """# Results

## Table I: every method on the dense suite

| method | paper row | success % (ours) | success % (paper) | in raw region % (ours) |
|---|---|---|---|---|
| rrtstar | RRT* | 100 | 100.00 | – |
| unet-rrtstar (7 min) | UNet-RRT* | 22 | 30.27 | – |
| mpnet-neural (same, no repair) | – | 36 | – | – |
| mpt-rrtstar (7 min) | MPT-RRT* | 0 | 99.40 | – |
| mpt-rrtstar-ee (7 min) | MPT-RRT*-EE | 100 | 100 | – |
| CP-RPN, equal budget (7 min, `cpu`) | CP-RPN + Voronoi | 100 | 99.60 | 64 |

## Table II: ablations

| variant | config / switches | connectivity acc. % (ours) | acc. % (paper) |
|---|---|---|---|
| w/o DAT & L_conn & L_topo | `cpu-global --no-conn --no-topo` | 20 | 87.31 |
| w/o L_conn & L_topo | `cpu --no-conn --no-topo` | 20 | 95.83 |
| full model | `cpu` | 64 | 99.60 |
"""


def _script():
    spec = importlib.util.spec_from_file_location("learning_curves", ROOT / "benchmarks" / "learning_curves.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _fake_curve(path: Path, values, metric: str, region: bool = False) -> None:
    path.mkdir(parents=True)
    lines = []
    for i, (m, v) in enumerate(zip((7.0, 15.0, 30.0, 45.0), values)):
        metrics = {metric: v, **({"region_px_mean": 9000.0 - 100 * i} if region else {})}
        lines.append(json.dumps({"kind": "mark" if i < len(values) - 1 else "end", "mark": m,
                                 "minutes": m + 0.01, "steps": 100 * (i + 1), "value": v,
                                 "metric": metric, "metrics": metrics}))
    (path / "curve.jsonl").write_text("\n".join(lines) + "\n")


def test_figure_from_fake_curves(tmp_path, capsys):
    lc = _script()
    runs = tmp_path / "runs"
    _fake_curve(runs / "unet", [20, 28, 31, 31.5], "in_mask_success_pct")
    _fake_curve(runs / "mpt", [0, 40, 85, 92], "in_mask_success_pct")
    _fake_curve(runs / "mpnet", [40, 70, 88], "neural_success_pct")
    for name, vals in (("full", [60, 85, 95, 97]), ("no-losses", [20, 60, 80]), ("no-dat", [20, 50, 75, 80])):
        _fake_curve(runs / name, vals, "rung0_pct", region=True)
    # no-deconv has no curve yet: drawn without it, and said so
    results = tmp_path / "results.md"
    results.write_text(RESULTS)
    out = tmp_path / "docs" / "learning_curves.png"
    assert lc.main(["--runs", str(runs), "--results", str(results), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    err = capsys.readouterr().err
    assert "no-deconv: no curve" in err
    # today's numbers come from the page; one it does not hold is left out and named
    assert "table2 no-deconv" in err and "w/o deconvolution decoder" in err
    found, missing = lc.todays_points(results)
    assert found == {"table1": {"unet": 22.0, "mpt": 0.0, "mpnet": 36.0, "full": 64.0},
                     "table2": {"full": 64.0, "no-losses": 20.0, "no-dat": 20.0}}
    assert len(missing) == 1


def test_protocol_script_parses():
    subprocess.run(["bash", "-n", str(ROOT / "benchmarks" / "train_equal_budget.sh")], check=True)
