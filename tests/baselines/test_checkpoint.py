"""Baseline checkpoints: round trip, the family registry, one-line errors on bad files."""
from __future__ import annotations

import pytest
import torch

from cprpn.baselines import mpt, unet
from cprpn.baselines.checkpoint import (
    default_baseline_weights,
    load_baseline,
    save_baseline,
)
from cprpn.errors import ConfigError, WeightsError


@pytest.mark.parametrize("mod", [unet, mpt], ids=lambda m: m.NAME)
def test_round_trip_rebuilds_the_same_model(tmp_path, mod):
    torch.manual_seed(0)
    model = mod.build_model(mod.TINY_CONFIG).eval()
    path = tmp_path / "w.pt"
    save_baseline(path, mod.NAME, mod.TINY_CONFIG, model, extra={"train": {"steps": 3}})
    name, config, loaded, meta = load_baseline(path)
    assert name == mod.NAME and config == mod.TINY_CONFIG and not loaded.training
    assert meta["planning"] == {"resolution_m": 0.1, "max_input_side": 320}
    assert meta["train"] == {"steps": 3}
    x = torch.randn(1, 2, 64, 64)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))
    assert not list(tmp_path.glob(".*tmp*"))  # atomic: no temporary left behind


def test_bad_files_are_one_line_weights_errors(tmp_path, tiny_ckpt):
    with pytest.raises(WeightsError, match="does not exist"):
        load_baseline(tmp_path / "missing.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(WeightsError, match="not a cprpn baseline checkpoint"):
        load_baseline(junk)
    with pytest.raises(WeightsError, match="CP-RPN"):
        load_baseline(tiny_ckpt)
    model = mpt.build_model(mpt.TINY_CONFIG)
    bad = tmp_path / "bad.pt"
    save_baseline(bad, "mpt", {**mpt.TINY_CONFIG, "d_model": 32}, model)
    with pytest.raises(WeightsError, match="do not match") as e:
        load_baseline(bad)
    assert "\n" not in str(e.value)


def test_unknown_family_and_default_path():
    with pytest.raises(ConfigError, match="unknown baseline"):
        save_baseline("x.pt", "resnet", {}, torch.nn.Linear(1, 1))
    p = default_baseline_weights("mpt")
    assert p.parts[-3:] == ("weights", "baselines", "mpt.pt")
