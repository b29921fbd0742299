"""The inference memory estimate and the guard that refuses oversized inputs before allocating."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from cprpn.cli import main as cli_main
from cprpn.errors import ConfigError, CprpnError, ResourceLimitError
from cprpn.models import CONFIGS, build_model
from cprpn.models.checkpoint import default_weights_path
from cprpn.models.export import InferenceSession
from cprpn.models.memory import (
    DEFAULT_MAX_INFERENCE_BYTES,
    MAX_BYTES_ENV,
    estimate_peak_bytes,
    max_inference_bytes,
    parse_bytes,
)


@pytest.fixture
def tiny_session(monkeypatch):
    monkeypatch.delenv(MAX_BYTES_ENV, raising=False)
    torch.manual_seed(0)
    return lambda **kw: InferenceSession(build_model("tiny"), "inference_mode", **kw)


def _x(side: int) -> np.ndarray:
    x = np.zeros((2, side, side), np.float32)
    x[0] = 1.0
    return x


def test_estimate_is_linear_in_area_once_the_cap_holds():
    cpu = CONFIGS["cpu"]
    e = {s: estimate_peak_bytes(cpu, s, s) for s in (960, 1920, 3840, 7680)}
    growth = [e[2 * s] - e[s] for s in (960, 1920, 3840)]
    assert growth[1] == pytest.approx(4 * growth[0], rel=1e-6)
    assert growth[2] == pytest.approx(4 * growth[1], rel=1e-6)
    # padding to multiples of 32 and the batch are counted
    assert estimate_peak_bytes(cpu, 481, 481) == estimate_peak_bytes(cpu, 512, 512)
    base = estimate_peak_bytes(cpu, 1, 1)
    assert estimate_peak_bytes(cpu, 960, 960, batch=2) - base == pytest.approx(
        2 * (e[960] - base), rel=0.01)
    # a bigger model costs more per pixel
    assert estimate_peak_bytes(CONFIGS["paper"], 960, 960) > e[960]


def test_guard_refuses_before_allocating_with_one_line(tiny_session):
    sess = tiny_session(max_bytes=1000)

    def boom(t):  # the forward must never be entered
        raise AssertionError("forward entered despite the memory guard")

    sess._logits = boom
    with pytest.raises(ResourceLimitError) as info:
        sess.predict_proba(_x(64))
    msg = str(info.value)
    assert "\n" not in msg and "64 x 64" in msg and MAX_BYTES_ENV in msg and "1000 bytes" in msg
    assert isinstance(info.value, CprpnError)
    with pytest.raises(ResourceLimitError):
        sess.logits_padded(torch.zeros(1, 2, 64, 64))


def test_guard_lets_inputs_under_the_limit_through(tiny_session):
    sess = tiny_session()
    assert sess.max_bytes == DEFAULT_MAX_INFERENCE_BYTES
    p = sess.predict_proba(_x(64))
    assert p.shape == (64, 64) and np.isfinite(p).all()
    limit = estimate_peak_bytes(CONFIGS["tiny"], 64, 64)
    assert tiny_session(max_bytes=limit).predict_proba(_x(64)).shape == (64, 64)
    with pytest.raises(ResourceLimitError):
        tiny_session(max_bytes=limit).predict_proba(_x(96))


def test_limit_from_argument_then_environment_then_default(monkeypatch):
    monkeypatch.delenv(MAX_BYTES_ENV, raising=False)
    assert max_inference_bytes() == DEFAULT_MAX_INFERENCE_BYTES
    monkeypatch.setenv(MAX_BYTES_ENV, "512M")
    assert max_inference_bytes() == 512 * 2 ** 20
    assert max_inference_bytes("2G") == 2 * 2 ** 30  # the argument wins
    monkeypatch.setenv(MAX_BYTES_ENV, "lots")
    with pytest.raises(ConfigError, match=MAX_BYTES_ENV):
        max_inference_bytes()
    values = ("1024", "1K", "1KiB", "1k", "0.5K", 7)
    assert [parse_bytes(v) for v in values] == [1024] * 4 + [512, 7]
    for bad in ("0", "-2G", "nan", "inf", "", True):
        with pytest.raises(ConfigError):
            parse_bytes(bad)


def test_cli_refuses_with_one_line_and_exit_1(tmp_path, monkeypatch, capsys):
    if not default_weights_path().is_file():
        pytest.skip("no shipped weights")
    occupied = np.zeros((96, 96), bool)
    occupied[5:60, 45:50] = True  # a wall: start cannot see goal, so the network must run
    np.save(tmp_path / "m.npy", occupied)
    monkeypatch.setenv(MAX_BYTES_ENV, "1M")
    rc = cli_main(["plan", "--map", str(tmp_path / "m.npy"), "--start", "10,10", "--goal",
                   "80,20", "--planner", "cprpn"])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert MAX_BYTES_ENV in err and "1 MiB" in err


_MEASURE = """
import json, sys
import numpy as np
from cprpn.bench.memory import MemoryProbe
from cprpn.models.checkpoint import load_default_model
from cprpn.models.export import InferenceSession
from cprpn.models.memory import estimate_peak_bytes
side = int(sys.argv[1])
sess = InferenceSession(load_default_model(), threads=1)
x = np.zeros((sess.model.config.in_chans, side, side), np.float32)
x[0] = 1.0
probe = MemoryProbe()
base = probe.before()
sess.predict_proba(x)
peak = base * 1024 + probe.after(base) * 2 ** 20
print(json.dumps({"mode": probe.mode, "peak": peak,
                  "est": estimate_peak_bytes(sess.model.config, side, side)}))
"""


@pytest.mark.slow
def test_estimate_within_2x_of_the_measured_peak():
    if not default_weights_path().is_file() or not Path("/proc/self/status").is_file():
        pytest.skip("needs the shipped weights and /proc")
    out = subprocess.run([sys.executable, "-c", _MEASURE, "960"], capture_output=True,
                         text=True, timeout=300, check=True)
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert 0.5 < r["est"] / r["peak"] < 2.0, r
