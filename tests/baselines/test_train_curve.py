"""train-baseline's time-marked evaluations (issue 21): they fire once, survive a resume, leave
the training alone; the plateau rule ends a run and a finished run trains nothing on resume."""
from __future__ import annotations

import pytest
import torch

from cprpn.baselines.train import LAST, read_run, train_baseline
from cprpn.train import curve as C
from cprpn.train.curve import read_curve

FAST_EVAL = dict(eval_problems=2, eval_size_px=64)
QUIET = {"say": lambda s: None}


def _marks(run):
    return [(r["kind"], r["mark"], r["steps"]) for r in read_curve(run / "curve.jsonl")]


@pytest.mark.parametrize("name,metric", [("mpt", "in_mask_success_pct"), ("mpnet", "neural_success_pct")])
def test_marks_fire_once_and_survive_a_resume(tmp_path, tiny_run, name, metric):
    run = tmp_path / name
    s1 = train_baseline(tiny_run(name, run, max_steps=2, eval_at=[1e-7], **FAST_EVAL), **QUIET)
    assert _marks(run) == [("mark", 1e-7, 1), ("end", None, 2)]
    assert s1["finished"] and s1["metric"] == metric
    rec = read_curve(run / "curve.jsonl")[0]
    assert rec["metric"] == metric and rec["value"] == rec["metrics"][metric] and rec["samples"] == 2
    if name == "mpt":
        assert {"mask_route_pct", "start_goal_in_mask_pct", "mask_px_mean"} <= set(rec["metrics"])
    s2 = train_baseline(tiny_run(name, run, max_steps=4, eval_at=[1e-7, 1e-6], resume=True,
                                 **FAST_EVAL), **QUIET)
    assert _marks(run) == [("mark", 1e-7, 1), ("end", None, 2), ("mark", 1e-6, 3), ("end", None, 4)]
    assert s2["step"] == 4 and s2["wall_minutes"] > s1["wall_minutes"]
    train_baseline(tiny_run(name, run, max_steps=4, eval_at=[1e-7, 1e-6], resume=True, **FAST_EVAL), **QUIET)
    assert len(_marks(run)) == 4


def test_evaluation_leaves_training_untouched(tmp_path, tiny_run):
    """MPT's dropout and negatives draw from the RNG streams an evaluation must not move."""
    train_baseline(tiny_run("mpt", tmp_path / "a", max_steps=3), **QUIET)
    train_baseline(tiny_run("mpt", tmp_path / "b", max_steps=3, eval_at=[1e-7], **FAST_EVAL), **QUIET)
    a, b = (read_run(tmp_path / x / LAST)["state_dict"] for x in "ab")
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_plateau_stops_and_a_resume_trains_nothing(tmp_path, tiny_run, monkeypatch):
    monkeypatch.setattr(C, "due_marks", lambda marks, minutes, done: [m for m in marks if m not in set(done)][:1])
    monkeypatch.setattr(C, "evaluate_model", lambda method, *a, **k: {C.PRIMARY_METRIC[method]: 40.0})
    cfg = dict(max_steps=10, eval_at=[1, 2, 3, 4], plateau_from=1e-9, **FAST_EVAL)
    s = train_baseline(tiny_run("unet", tmp_path / "p", **cfg), **QUIET)
    assert s["stopped"] == "plateau" and s["step"] == 3 and s["stop_note"].startswith("plateau")
    again = train_baseline(tiny_run("unet", tmp_path / "p", resume=True, **cfg), **QUIET)
    assert again["stopped"] == "plateau" and again["step"] == 3 and len(_marks(tmp_path / "p")) == 3


def test_cli_flags_reach_the_config(tiny_data, tmp_path):
    from cprpn.cli import build_parser
    from cprpn.cli.baselines_cmd import config_from_args

    args = build_parser().parse_args(
        ["train-baseline", "mpnet", "--data", tiny_data["train"], "--out", str(tmp_path / "c"),
         "--eval-at", "7,15,30,45", "--eval-problems", "3", "--plateau-from", "30",
         "--max-minutes", "45"])
    cfg = config_from_args(args)
    assert cfg.eval_at == [7, 15, 30, 45] and cfg.eval_problems == 3 and cfg.plateau_from == 30
    assert cfg.protocol().budget_minutes == 45
