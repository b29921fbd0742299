"""Checkpoints: round trip, metadata, and a clear WeightsError for every bad file."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from cprpn.errors import WeightsError
from cprpn.models import (
    build_model,
    default_weights_path,
    load_checkpoint,
    load_default_model,
    load_model,
    save_checkpoint,
)


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = build_model("tiny")
    # move BatchNorm statistics away from their defaults so the buffers are tested too
    m.train()
    with torch.no_grad():
        m(torch.rand(2, 2, 64, 64))
    return m.eval()


def test_round_trip_identical_outputs(model, tmp_path):
    path = save_checkpoint(tmp_path / "sub" / "m.pt", model,
                           extra={"epoch": 3, "val_iou": np.float64(0.5), "hist": [1.0, 2.0],
                                  "opt": {"state": {0: {"step": torch.tensor(5.0)}}}})
    loaded = load_model(path)
    assert not loaded.training
    assert loaded.config == model.config
    x = torch.rand(1, 2, 50, 70, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model(x), rtol=0, atol=0)
    ck = load_checkpoint(path)
    assert ck["extra"]["epoch"] == 3 and ck["extra"]["val_iou"] == 0.5
    assert ck["extra"]["opt"]["state"][0]["step"].item() == 5.0
    # plain content: loads with weights_only=True
    raw = torch.load(path, weights_only=True)
    assert raw["format"] == "cprpn-checkpoint" and isinstance(raw["config"]["dims"], list)
    assert not list(path.parent.glob("*.tmp"))  # atomic write left no temp file


def test_half_precision_file_loads_as_float32(model, tmp_path):
    full, half = save_checkpoint(tmp_path / "f.pt", model), save_checkpoint(tmp_path / "h.pt", model, half=True)
    assert half.stat().st_size < 0.7 * full.stat().st_size
    key = next(k for k, v in model.state_dict().items() if v.is_floating_point())
    assert torch.load(half, weights_only=True)["state_dict"][key].dtype == torch.float16
    loaded = load_model(half)
    assert all(p.dtype == torch.float32 for p in loaded.parameters())
    x = torch.rand(1, 2, 64, 64, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        torch.testing.assert_close(loaded(x), model(x), rtol=0, atol=2e-2)


def test_missing_file(tmp_path):
    with pytest.raises(WeightsError, match="does not exist"):
        load_model(tmp_path / "nope.pt")


def test_truncated_file(model, tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", model)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(WeightsError, match="corrupt, truncated"):
        load_model(path)


def test_garbage_file(tmp_path):
    path = tmp_path / "m.pt"
    path.write_bytes(b"this is not a checkpoint\n" * 10)
    with pytest.raises(WeightsError, match="corrupt, truncated"):
        load_checkpoint(path)


def test_plain_state_dict_is_not_a_checkpoint(model, tmp_path):
    path = tmp_path / "sd.pt"
    torch.save(model.state_dict(), path)
    with pytest.raises(WeightsError, match="not a cprpn checkpoint"):
        load_model(path)


def test_state_dict_that_does_not_match_config(model, tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", model)
    ck = torch.load(path, weights_only=True)
    ck["config"]["dims"] = [16, 16, 32, 64]
    torch.save(ck, path)
    with pytest.raises(WeightsError, match="do not match.*another shape"):
        load_model(path)
    ck["config"]["dims"] = [8, 16, 32, 64]
    del ck["state_dict"]["decoder.head.weight"]
    torch.save(ck, path)
    with pytest.raises(WeightsError, match="missing.*decoder.head.weight"):
        load_model(path)


def test_bad_stored_config(model, tmp_path):
    path = save_checkpoint(tmp_path / "m.pt", model)
    ck = torch.load(path, weights_only=True)
    ck["config"]["colour"] = "red"
    torch.save(ck, path)
    with pytest.raises(WeightsError, match="config is invalid.*colour"):
        load_model(path)
    ck["version"] = 99
    torch.save(ck, path)
    with pytest.raises(WeightsError, match="version 99"):
        load_checkpoint(path)


def test_unstorable_extra(model, tmp_path):
    with pytest.raises(WeightsError, match="type object"):
        save_checkpoint(tmp_path / "m.pt", model, extra={"x": object()})
    assert not (tmp_path / "m.pt").exists()


def test_default_weights(monkeypatch, tmp_path, model):
    path = default_weights_path()
    assert path.name == "cprpn_cpu.pt" and path.parent.name == "weights"
    fake = tmp_path / "weights" / "cprpn_cpu.pt"
    monkeypatch.setattr("cprpn.models.checkpoint.default_weights_path", lambda: fake)
    with pytest.raises(WeightsError, match="no shipped CP-RPN weights"):
        load_default_model()
    save_checkpoint(fake, model)
    assert load_default_model().config == model.config


def test_shipped_networks_are_found_by_name(monkeypatch, tmp_path):
    from cprpn.models.checkpoint import SHIPPED_WEIGHTS, weights_path

    assert weights_path(None) == default_weights_path()
    for name, file in SHIPPED_WEIGHTS.items():
        p = weights_path(name)
        assert p.name == file and p.parent == default_weights_path().parent
    assert weights_path(tmp_path / "x.pt") == tmp_path / "x.pt"
    monkeypatch.chdir(tmp_path)
    (tmp_path / "nano").write_bytes(b"")  # a file of that name in the working folder wins
    assert weights_path("nano") == __import__("pathlib").Path("nano")
