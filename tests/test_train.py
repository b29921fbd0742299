"""The trainer: learning, exact resume, signal stop, time/step caps, files, config, DDP."""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from cprpn.data.build import build_dataset
from cprpn.data.store import CorridorDataset
from cprpn.errors import ConfigError
from cprpn.models.checkpoint import load_checkpoint, load_model
from cprpn.models.cprpn import CONFIGS
from cprpn.train import (TrainConfig, epoch_order, lr_factor, rank_indices, resolve_warmup,
                         train)

BIN = Path(sys.executable).parent
# tiny model with stochastic depth, so the resume tests also cover the torch RNG stream
MODEL = CONFIGS["tiny"].replace(drop_path=0.2).to_dict()


@pytest.fixture(scope="module")
def data(tmp_path_factory) -> dict[str, str]:
    root = tmp_path_factory.mktemp("trainsets")
    kw = dict(size_px=64, envs_per_shard=2, halfwidth_px=3.0, progress=False)
    build_dataset(root / "train", n_envs=4, pairs_per_env=4, **kw)  # 16 samples, 2 shards
    build_dataset(root / "val", n_envs=2, pairs_per_env=2, seed_offset=100_000, **kw)
    return {"train": str(root / "train"), "val": str(root / "val")}


def _cfg(data: dict[str, str], out: Path, **kw) -> TrainConfig:
    base = dict(data=[data["train"]], val_data=[data["val"]], out=str(out), model=MODEL,
                batch_size=2, epochs=2, threads=1, progress=False, log_every_steps=1,
                topo_every=3, checkpoint_every_minutes=0, plot_every_minutes=None)
    base.update(kw)
    return TrainConfig(**base)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_checkpoint(path)["state_dict"]


def _assert_identical(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"{k} differs"


def test_schedule_and_warmup():
    assert [lr_factor(s, 4, 20, "cosine", 0.1) for s in range(4)] == [0.25, 0.5, 0.75, 1.0]
    assert lr_factor(19, 4, 20, "cosine", 0.1) == pytest.approx(0.1)
    mid = lr_factor(11, 4, 20, "cosine", 0.0)  # half way through the decay
    assert mid == pytest.approx(0.5)
    assert lr_factor(15, 4, 20, "invsqrt", 0.0) == pytest.approx(0.5)  # sqrt(4 / 16)
    assert lr_factor(99, 4, 20, "constant", 0.0) == 1.0
    cfg = TrainConfig(data=["x"])
    assert resolve_warmup(cfg, 1000) == 50 and resolve_warmup(cfg, 10**6) == 3200
    assert resolve_warmup(cfg.replace(warmup_steps=7), 1000) == 7


def test_config_rejects_unknown_and_bad_values():
    with pytest.raises(ConfigError, match="unknown keys"):
        TrainConfig.from_dict({"data": ["x"], "learning_rate": 1e-3})
    with pytest.raises(ConfigError):
        TrainConfig(data=["x"], batch_size=0)
    with pytest.raises(ConfigError):
        TrainConfig(data=["x"], schedule="linear")
    cfg = TrainConfig(data="one/dir", class_weight=(1, 3))
    assert cfg.data == ["one/dir"] and cfg.class_weight == [1.0, 3.0]
    assert TrainConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg


def test_epoch_order_and_rank_split(data):
    ds = CorridorDataset(data["train"])
    o1 = epoch_order(ds, 0, 3, 2)
    assert np.array_equal(o1, epoch_order(ds, 0, 3, 2))  # a pure function of (seed, epoch)
    assert sorted(o1.tolist()) == list(range(len(ds)))
    assert not np.array_equal(o1, epoch_order(ds, 0, 4, 2))
    # DDP: global batch g of W ranks x b is the single-process batch g of W * b samples
    single = rank_indices(o1, 1, 4, 4, 0, 1)
    ranks = [rank_indices(o1, 1, 4, 2, r, 2) for r in range(2)]
    for g in range(3):
        assert ranks[0][2 * g:2 * g + 2] + ranks[1][2 * g:2 * g + 2] == single[4 * g:4 * g + 4]


def test_overfits_a_tiny_set_and_writes_every_file(data, tmp_path):
    out = tmp_path / "run"
    cfg = _cfg(data, out, max_train_samples=4, batch_size=1, epochs=6, lr=3e-3, warmup_steps=2,
               schedule="constant", augment=False, topo_every=5, plot_every_minutes=60.0)
    s = train(cfg)
    assert s["stopped"] == "done" and s["step"] == 24 and s["epoch"] == 6
    hist = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    losses = [r["loss"] for r in hist if r["kind"] == "train"]
    assert len(losses) == 24
    assert np.mean(losses[-4:]) < 0.7 * np.mean(losses[:4])
    vals = [r for r in hist if r["kind"] == "val"]
    assert len(vals) == 6 and all(0 <= r["val_conn"] <= 1 and 0 <= r["val_iou"] <= 1
                                   for r in vals)
    assert any(r["topo"] is not None for r in hist if r["kind"] == "train")
    rows = (out / "metrics.csv").read_text().splitlines()
    assert rows[0].startswith("kind,step,epoch") and len(rows) == 1 + len(hist)
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert TrainConfig.from_dict(json.loads((out / "config.json").read_text())) == cfg
    assert json.loads((out / "summary.json").read_text())["step"] == 24
    model = load_model(out / "best.pt")  # directly usable for inference
    assert not model.training
    best = load_checkpoint(out / "best.pt")["extra"]["best"]
    assert best["val_conn"] == max(r["val_conn"] for r in vals)
    with pytest.raises(ConfigError, match="already holds a run"):
        train(cfg)  # never silently overwrite a run
    with pytest.raises(ConfigError, match="different setup"):
        train(cfg.replace(resume=True, lr=1e-3))


def test_resume_is_bit_exact(data, tmp_path):
    # 8 steps per epoch; stop at 5 (mid-epoch 0), resume to 11 (across the epoch-end
    # validation and into epoch 1), against a straight run to 11.
    straight = train(_cfg(data, tmp_path / "a", max_steps=11))
    assert straight["stopped"] == "max_steps" and straight["step"] == 11
    first = train(_cfg(data, tmp_path / "b", max_steps=5))
    assert first["stopped"] == "max_steps" and first["batch_in_epoch"] == 5
    second = train(_cfg(data, tmp_path / "b", max_steps=11, resume=True))
    assert second["step"] == 11 and second["epoch"] == 1
    _assert_identical(_weights(tmp_path / "a" / "last.pt"), _weights(tmp_path / "b" / "last.pt"))
    ea = load_checkpoint(tmp_path / "a" / "last.pt")["extra"]
    eb = load_checkpoint(tmp_path / "b" / "last.pt")["extra"]
    _assert_identical(ea["optimizer"]["state"][0], eb["optimizer"]["state"][0])
    drop = ("elapsed_s", "steps_per_s")
    strip = lambda h: [{k: v for k, v in r.items() if k not in drop} for r in h]  # noqa: E731
    assert strip(ea["history"]) == strip(eb["history"])


def test_max_minutes_stops_cleanly_and_resumes(data, tmp_path):
    s = train(_cfg(data, tmp_path / "r", max_minutes=1e-6))
    assert s["stopped"] == "max_minutes" and s["step"] == 1
    ck = load_checkpoint(tmp_path / "r" / "last.pt")["extra"]["progress"]
    assert ck["step"] == 1 and ck["batch_in_epoch"] == 1
    s2 = train(_cfg(data, tmp_path / "r", resume=True, max_steps=3))
    assert s2["step"] == 3 and s2["stopped"] == "max_steps"


def test_sigint_saves_and_resume_matches_straight_run(data, tmp_path, capsys):
    # The signal comes from another thread once training is under way (the trainer's handler
    # runs in the main thread, as it would for Ctrl-C), at a step the test does not choose.
    out = tmp_path / "sig"
    cfg = _cfg(data, out, epochs=40)
    log = out / "metrics.jsonl"

    def interrupt() -> None:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if log.exists() and len(log.read_text().splitlines()) >= 3:
                break
            time.sleep(0.01)
        os.kill(os.getpid(), signal.SIGINT)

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
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handler restored
    resumed = train(cfg.replace(resume=True, max_steps=k + 2))
    assert resumed["step"] == k + 2
    train(cfg.replace(out=str(tmp_path / "straight"), max_steps=k + 2))
    _assert_identical(_weights(out / "last.pt"), _weights(tmp_path / "straight" / "last.pt"))


def test_cli_resume_reads_the_saved_config_and_applies_given_flags(data, tmp_path):
    from cprpn.cli import build_parser
    from cprpn.cli.train_cmd import config_from_args

    out = tmp_path / "cli"
    parser = build_parser()
    args = parser.parse_args(["train", "--data", data["train"], "--out", str(out), "--model",
                              "tiny", "--lr", "0.002", "--no-topo", "--class-weight", "1", "3"])
    cfg = config_from_args(args)
    assert (cfg.model, cfg.lr, cfg.use_topo, cfg.class_weight) == ("tiny", 0.002, False, [1.0, 3.0])
    assert cfg.batch_size == TrainConfig().batch_size and not cfg.resume
    out.mkdir()
    (out / "config.json").write_text(json.dumps(cfg.to_dict()))
    resumed = config_from_args(parser.parse_args(["train", "--out", str(out), "--resume",
                                                  "--max-minutes", "30"]))
    assert resumed == cfg.replace(resume=True, max_minutes=30.0)
    with pytest.raises(ConfigError, match="--data is required"):
        config_from_args(parser.parse_args(["train", "--out", str(tmp_path / "none")]))


@pytest.mark.skipif(shutil.which("torchrun", path=str(BIN)) is None, reason="no torchrun")
def test_ddp_two_processes_gloo_keep_identical_weights(data, tmp_path):
    out = tmp_path / "ddp"
    cmd = [str(BIN / "torchrun"), "--standalone", "--nproc_per_node", "2",
           str(BIN / "cprpn"), "train", "--data", data["train"], "--val-data", data["val"],
           "--out", str(out), "--model", "tiny", "--batch-size", "2", "--epochs", "1",
           "--max-steps", "3", "--threads", "1", "--no-progress", "--device", "cpu"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stdout + res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["world_size"] == 2 and s["step"] == 3 and s["steps_per_epoch"] == 4  # 16 / (2 x 2)
    shas = s["rank_params_sha1"]
    assert len(shas) == 2 and shas[0] == shas[1]
    assert load_checkpoint(out / "last.pt")["extra"]["progress"]["world_size"] == 2
    assert len(load_checkpoint(out / "last.pt")["extra"]["rng"]) == 2


def test_worker_processes_load_the_same_batches(data, tmp_path):
    a = train(_cfg(data, tmp_path / "w0", max_steps=3, num_workers=0))
    b = train(_cfg(data, tmp_path / "w2", max_steps=3, num_workers=2))
    assert a["step"] == b["step"] == 3
    _assert_identical(_weights(tmp_path / "w0" / "last.pt"), _weights(tmp_path / "w2" / "last.pt"))


def test_init_weights_starts_a_new_run_from_a_checkpoint(data, tmp_path):
    from cprpn.models.checkpoint import save_checkpoint
    from cprpn.models.cprpn import build_model

    torch.manual_seed(123)
    src = save_checkpoint(tmp_path / "src.pt", build_model(MODEL))
    # max_steps=1 with lr ~0: the run's weights are the initial ones, i.e. the given checkpoint's
    out = tmp_path / "ft"
    train(_cfg(data, out, init_weights=str(src), max_steps=1, lr=1e-30, schedule="constant",
               warmup_steps=1, weight_decay=0.0))
    got, want = _weights(out / "last.pt"), _weights(src)
    params = [n for n, _ in build_model(MODEL).named_parameters()]  # BatchNorm buffers do move
    assert all(torch.allclose(got[k], want[k], atol=1e-6) for k in params)
    assert not torch.allclose(_weights(src)[params[0]], build_model(MODEL).state_dict()[params[0]])
    with pytest.raises(ConfigError, match="different model config"):
        train(_cfg(data, tmp_path / "bad", init_weights=str(src), model="tiny-bilinear", max_steps=1))
