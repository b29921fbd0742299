"""Distillation: the loss term, and a run that learns from a frozen teacher beside the masks."""
from __future__ import annotations

import json

import pytest
import torch

from cprpn.errors import ConfigError
from cprpn.losses import distill_loss
from cprpn.models.checkpoint import load_checkpoint, save_checkpoint
from cprpn.models.cprpn import CONFIGS, build_model
from cprpn.train import train


def test_distill_loss_is_zero_at_the_teacher_and_pulls_towards_it():
    torch.manual_seed(0)
    teacher = torch.randn(2, 2, 8, 8)
    assert float(distill_loss(teacher.clone(), teacher)) == pytest.approx(0.0, abs=1e-7)
    student = torch.zeros(2, 2, 8, 8, requires_grad=True)
    loss = distill_loss(student, teacher, temperature=2.0)
    assert float(loss.detach()) > 0
    loss.backward()
    with torch.no_grad():  # one gradient step lowers the loss: the gradient points at the teacher
        after = distill_loss(student - 0.5 * student.grad, teacher, temperature=2.0)
    assert float(after) < float(loss.detach())
    with pytest.raises(ConfigError, match="differ in shape"):
        distill_loss(torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 8))


def test_a_student_trains_from_a_frozen_teacher(make_cfg, model_cfg, tmp_path):
    torch.manual_seed(1)
    teacher_path = save_checkpoint(tmp_path / "teacher.pt", build_model(model_cfg))
    before = load_checkpoint(teacher_path)["state_dict"]
    student = CONFIGS["tiny"].replace(out_stride=2).to_dict()
    out = tmp_path / "student"
    s = train(make_cfg(out, model=student, teacher=str(teacher_path), lambda_distill=2.0,
                       distill_temperature=2.0, max_steps=4))
    assert s["step"] == 4
    recs = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    train_recs = [r for r in recs if r["kind"] == "train"]
    assert train_recs and all(r["distill"] is not None and r["distill"] > 0 for r in train_recs)
    for r in train_recs:  # one step per record: total = CE + L_conn (+ 0.05 L_topo) + 2 distill
        parts = r["ce"] + r["conn"] + 0.05 * (r["topo"] or 0.0) + 2.0 * r["distill"]
        assert r["loss"] == pytest.approx(parts, rel=1e-5, abs=1e-6)
    after = load_checkpoint(teacher_path)["state_dict"]
    assert all(torch.equal(before[k], after[k]) for k in before)  # the teacher is never written
    assert load_checkpoint(out / "last.pt")["config"]["out_stride"] == 2


def test_a_teacher_reading_other_inputs_is_refused(make_cfg, tmp_path):
    teacher_path = save_checkpoint(tmp_path / "hint.pt", build_model("tiny-hint"))
    with pytest.raises(ConfigError, match="input channels"):
        train(make_cfg(tmp_path / "bad", teacher=str(teacher_path), max_steps=1))
    with pytest.raises(ConfigError, match="distill_temperature"):
        make_cfg(tmp_path / "bad2", distill_temperature=0.0)
