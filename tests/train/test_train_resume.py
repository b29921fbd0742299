"""Exact resume: stopped by max_steps, max_minutes or SIGINT, a resumed run matches a straight one
bit for bit."""
from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from cprpn.models.checkpoint import load_checkpoint
from cprpn.train import train


@pytest.mark.slow
def test_resume_is_bit_exact(make_cfg, assert_identical, tmp_path):
    # 8 steps per epoch; stop at 5 (mid-epoch 0), resume to 11 (across the epoch-end
    # validation and into epoch 1), against a straight run to 11.
    straight = train(make_cfg(tmp_path / "a", max_steps=11))
    assert straight["stopped"] == "max_steps" and straight["step"] == 11
    first = train(make_cfg(tmp_path / "b", max_steps=5))
    assert first["stopped"] == "max_steps" and first["batch_in_epoch"] == 5
    second = train(make_cfg(tmp_path / "b", max_steps=11, resume=True))
    assert second["step"] == 11 and second["epoch"] == 1
    assert_identical(tmp_path / "a" / "last.pt", tmp_path / "b" / "last.pt")
    ea = load_checkpoint(tmp_path / "a" / "last.pt")["extra"]
    eb = load_checkpoint(tmp_path / "b" / "last.pt")["extra"]
    assert_identical(ea["optimizer"]["state"][0], eb["optimizer"]["state"][0])
    drop = ("elapsed_s", "steps_per_s")
    strip = lambda h: [{k: v for k, v in r.items() if k not in drop} for r in h]  # noqa: E731
    assert strip(ea["history"]) == strip(eb["history"])


def test_max_minutes_stops_cleanly_and_resumes(make_cfg, tmp_path):
    s = train(make_cfg(tmp_path / "r", max_minutes=1e-6))
    assert s["stopped"] == "max_minutes" and s["step"] == 1
    ck = load_checkpoint(tmp_path / "r" / "last.pt")["extra"]["progress"]
    assert ck["step"] == 1 and ck["batch_in_epoch"] == 1
    s2 = train(make_cfg(tmp_path / "r", resume=True, max_steps=3))
    assert s2["step"] == 3 and s2["stopped"] == "max_steps"


def test_sigint_saves_and_resume_matches_straight_run(make_cfg, assert_identical, tmp_path,
                                                      capsys):
    # The signal comes from another thread once training is under way (the trainer's handler
    # runs in the main thread, as it would for Ctrl-C), at a step the test does not choose.
    out = tmp_path / "sig"
    cfg = make_cfg(out, epochs=40)
    log = out / "metrics.jsonl"

    def interrupt() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and len(log.read_text().splitlines()) >= 3:
                break
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

    before = signal.getsignal(signal.SIGINT)  # SIG_IGN when started in the background by a shell
    thread = threading.Thread(target=interrupt)
    thread.start()
    try:
        summary = train(cfg)
    finally:
        thread.join()
    k = summary["step"]
    assert summary["stopped"] == "signal" and summary["signal"] == signal.SIGINT
    assert 3 <= k < summary["total_steps"]
    err = capsys.readouterr()
    assert "SIGINT: stopping after this step" in err.err and "--resume" in err.out
    assert load_checkpoint(out / "last.pt")["extra"]["progress"]["step"] == k
    assert signal.getsignal(signal.SIGINT) is before  # handler restored
    resumed = train(cfg.replace(resume=True, max_steps=k + 2))
    assert resumed["step"] == k + 2
    train(cfg.replace(out=str(tmp_path / "straight"), max_steps=k + 2))
    assert_identical(out / "last.pt", tmp_path / "straight" / "last.pt")
