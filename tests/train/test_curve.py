"""The budgeted protocol (issue 21): eval marks, the plateau rule, curve.jsonl, and the CP-RPN
trainer's time-marked evaluations (they fire once, survive a resume, leave the training alone)."""
from __future__ import annotations

import json

import pytest

from cprpn.errors import ConfigError
from cprpn.train import curve as C
from cprpn.train import train
from cprpn.train.curve import (BUDGET, PLATEAU, append_curve, due_marks, parse_marks,
                               protocol_stop, read_curve)

FAST_EVAL = dict(eval_problems=2, eval_size_px=64)


# --- the pure pieces ---------------------------------------------------------------------------

def test_parse_marks():
    assert parse_marks("45, 7,15,30,7") == [7.0, 15.0, 30.0, 45.0]
    assert parse_marks(None) == [] and parse_marks("") == [] and parse_marks([2, 1]) == [1.0, 2.0]
    for bad in ("7,x", "0,5", "-1", "inf"):
        with pytest.raises(ConfigError):
            parse_marks(bad)


def test_due_marks():
    marks = [7, 15, 30, 45]
    assert due_marks(marks, 6.9, []) == []
    assert due_marks(marks, 7.0, []) == [7]
    assert due_marks(marks, 16, [7]) == [15]
    assert due_marks(marks, 31, []) == [7, 15, 30]  # a late start: all of them at once
    assert due_marks(marks, 99, [7, 15, 30, 45]) == []


RULE = dict(budget_minutes=45, plateau_from=30, min_gain=1.0)


@pytest.mark.parametrize("points,minutes,want", [
    ([], 10, None),
    ([(7, 10), (15, 10.5), (30, 11)], 45, BUDGET),                  # the budget, whatever the curve
    ([(7, 10), (15, 10.5), (30, 11)], 30, PLATEAU),                 # +0.5, +0.5: a plateau at 30
    ([(7, 10), (15, 10.5), (30, 12)], 30, None),                    # the last pair gained 1.5
    ([(7, 10), (15, 12), (30, 12.5)], 30, None),                    # the first pair gained 2
    ([(7, 10), (15, 11), (30, 11.5)], 30, None),                    # exactly 1 point is a gain
    ([(7, 50), (15, 40), (30, 30)], 30, PLATEAU),                   # falling counts as < 1 point
    ([(7, 0), (15, 0), (30, 0)], 30, None),                         # never above 0: keep training
    ([(1, 10), (7, 10), (15, 10)], 15, None),                       # before 30 minutes: never
    ([(7, 10), (15, 10.5)], 30, None),                              # two evaluations: one pair only
    ([(7, 5), (15, 40), (30, 60), (45, 60.2)], 44.9, None),         # the last two pairs: +20, +0.2
    ([(7, 5), (15, 60), (30, 60.5), (40, 60.9)], 40, PLATEAU),
])
def test_protocol_stop(points, minutes, want):
    assert protocol_stop(points, minutes, **RULE) == want


def test_protocol_stop_without_plateau_or_budget():
    flat = [(7, 10), (15, 10), (30, 10)]
    assert protocol_stop(flat, 30, budget_minutes=None, plateau_from=None) is None
    assert protocol_stop(flat, 1e9, budget_minutes=None, plateau_from=30) == PLATEAU


def test_stop_note_says_which():
    note = C.stop_note(PLATEAU, [(7, 10), (15, 10.5), (30, 11)], 30.2, "rung0_pct")
    assert note.startswith("plateau at 30.0 min") and "10 → 10.5 → 11" in note
    assert C.stop_note(BUDGET, [(45, 80)], 45.0, "rung0_pct", budget_minutes=45).startswith("budget")


def test_protocol_fields_are_checked():
    with pytest.raises(ConfigError, match="three eval marks"):
        C.EvalProtocol((7, 15), plateau_from=30)
    with pytest.raises(ConfigError, match="eval_problems"):
        C.EvalProtocol((7,), n_problems=0)
    assert not C.EvalProtocol().active and C.EvalProtocol((7, 15, 30), plateau_from=30).active


def test_curve_appends_atomically(tmp_path, monkeypatch):
    path = tmp_path / "curve.jsonl"
    append_curve(path, {"kind": "mark", "mark": 7, "minutes": 7.1, "value": 1.0})
    append_curve(path, {"kind": "mark", "mark": 15, "minutes": 15.2, "value": 2.0})
    before = path.read_bytes()

    def broken(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr("cprpn.fsutil.os.replace", broken)
    with pytest.raises(OSError):
        append_curve(path, {"kind": "mark", "mark": 30, "minutes": 30.0, "value": 3.0})
    monkeypatch.undo()
    assert path.read_bytes() == before  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["curve.jsonl"]  # no temporary left
    assert [r["mark"] for r in read_curve(path)] == [7, 15]
    assert C.curve_points(read_curve(path)) == [(7.1, 1.0), (15.2, 2.0)]
    path.write_text(before.decode() + '{"kind": "mark", "mark"')  # a damaged file says so
    with pytest.raises(C.CprpnError, match="damaged"):
        read_curve(path)


def test_validation_problems_are_fixed_and_not_test_problems():
    a, b = C.validation_problems(3, 64), C.validation_problems(3, 64)
    assert len(a) == 3 and all(p.free.shape == (64, 64) for p in a)
    assert [(p.start, p.goal) for p in a] == [(q.start, q.goal) for q in b]
    assert "env seeds 100000-100002" in C.problem_set_label(3, 64)  # the val split, not 200,000+


# --- the CP-RPN trainer ------------------------------------------------------------------------

def _curve(run):
    return read_curve(run / "curve.jsonl")


def test_marks_fire_once_and_survive_a_resume(make_cfg, tmp_path):
    run = tmp_path / "r"
    s1 = train(make_cfg(run, max_steps=2, eval_at=[1e-7], **FAST_EVAL))
    recs = _curve(run)
    assert [(r["kind"], r["mark"], r["steps"]) for r in recs] == [("mark", 1e-7, 1), ("end", None, 2)]
    assert s1["finished"] and s1["evaluations"] == 2 and s1["final_eval"]["steps"] == 2
    r0 = recs[0]
    assert r0["method"] == "cprpn" and r0["metric"] == "rung0_pct" and r0["value"] == r0["metrics"]["rung0_pct"]
    assert r0["samples"] == 2 and r0["minutes"] > 0 and r0["cpu_s"] >= 0 and r0["wall_s"] > 0
    assert {"rung0_pct", "region_px_mean", "success_pct"} <= set(r0["metrics"]) and r0["n_problems"] == 2
    # resumed with one more mark: the first is not evaluated again, the new one fires once
    s2 = train(make_cfg(run, max_steps=4, eval_at=[1e-7, 1e-6], resume=True, **FAST_EVAL))
    recs = _curve(run)
    assert [(r["kind"], r["mark"], r["steps"]) for r in recs] == [
        ("mark", 1e-7, 1), ("end", None, 2), ("mark", 1e-6, 3), ("end", None, 4)]
    assert s2["train_minutes"] > s1["train_minutes"] and s2["samples_seen"] == 8
    # nothing left to do: a rerun trains nothing and evaluates nothing
    s3 = train(make_cfg(run, max_steps=4, eval_at=[1e-7, 1e-6], resume=True, **FAST_EVAL))
    assert s3["step"] == 4 and len(_curve(run)) == 4


def test_evaluation_leaves_training_untouched(make_cfg, assert_identical, tmp_path):
    train(make_cfg(tmp_path / "a", max_steps=3))
    train(make_cfg(tmp_path / "b", max_steps=3, eval_at=[1e-7], **FAST_EVAL))
    assert len(_curve(tmp_path / "b")) == 2
    assert_identical(tmp_path / "a" / "last.pt", tmp_path / "b" / "last.pt")


def _one_mark_per_step(monkeypatch, value):
    """Each step reaches the next mark (the test cannot wait for minutes), each evaluation
    measures ``value``."""
    monkeypatch.setattr(C, "due_marks", lambda marks, minutes, done: [m for m in marks if m not in set(done)][:1])
    monkeypatch.setattr(C, "evaluate_model", lambda method, *a, **k: {C.PRIMARY_METRIC[method]: value})


def test_plateau_stops_and_a_resume_trains_nothing(make_cfg, tmp_path, monkeypatch):
    _one_mark_per_step(monkeypatch, 50.0)
    run = tmp_path / "p"
    cfg = dict(max_steps=12, eval_at=[1, 2, 3, 4], plateau_from=1e-9, **FAST_EVAL)
    s = train(make_cfg(run, **cfg))
    assert s["stopped"] == "plateau" and s["step"] == 3 and s["finished"]
    assert s["stop_note"].startswith("plateau") and len(_curve(run)) == 3  # no extra end record
    again = train(make_cfg(run, resume=True, **cfg))
    assert again["stopped"] == "plateau" and again["step"] == 3 and len(_curve(run)) == 3
    summary = json.loads((run / "summary.json").read_text())
    assert summary["stopped"] == "plateau" and summary["metric"] == "rung0_pct"


def test_no_plateau_at_zero_and_the_train_minute_budget(make_cfg, tmp_path, monkeypatch):
    _one_mark_per_step(monkeypatch, 0.0)
    s = train(make_cfg(tmp_path / "z", max_steps=5, eval_at=[1, 2, 3, 4], plateau_from=1e-9, **FAST_EVAL))
    assert s["stopped"] == "max_steps" and s["step"] == 5
    s = train(make_cfg(tmp_path / "m", max_train_minutes=1e-7))
    assert s["stopped"] == "max_train_minutes" and s["step"] == 1 and s["finished"]
    assert train(make_cfg(tmp_path / "m", max_train_minutes=1e-7, resume=True))["step"] == 1


def test_cli_flags_reach_the_config(data, tmp_path):
    from cprpn.cli import build_parser
    from cprpn.cli.train_cmd import config_from_args

    args = build_parser().parse_args(
        ["train", "--data", data["train"], "--out", str(tmp_path / "c"), "--eval-at", "45,7,15,30",
         "--eval-problems", "5", "--plateau-from", "30", "--plateau-gain", "0.5",
         "--max-train-minutes", "45"])
    cfg = config_from_args(args)
    assert cfg.eval_at == [7, 15, 30, 45] and cfg.eval_problems == 5 and cfg.plateau_gain == 0.5
    assert cfg.protocol().budget_minutes == 45 and cfg.protocol().plateau_from == 30
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--out", "x", "--eval-at", "7,zero"])
