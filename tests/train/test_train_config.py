"""TrainConfig: strict keys and values, JSON round trip, and the CLI's resume/override rules."""
from __future__ import annotations

import json

import pytest

from cprpn.errors import ConfigError
from cprpn.train import TrainConfig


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


def test_cli_resume_reads_the_saved_config_and_applies_given_flags(tmp_path):
    from cprpn.cli import build_parser
    from cprpn.cli.train_cmd import config_from_args

    out = tmp_path / "cli"
    parser = build_parser()
    args = parser.parse_args(["train", "--data", str(tmp_path / "train"), "--out", str(out),
                              "--model", "tiny", "--lr", "0.002", "--no-topo", "--class-weight",
                              "1", "3"])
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
