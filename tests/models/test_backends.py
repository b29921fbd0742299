"""One rule for the optional inference backends (models.backends), used by the CLI and the bench;
torch-free."""
from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest

from cprpn.bench import runner as R
from cprpn.cli import check_backend
from cprpn.errors import ConfigError
from cprpn.models.backends import missing_backend


@pytest.fixture
def without(monkeypatch):
    """Pretend the named optional modules are not installed and the other one is."""
    real = importlib.util.find_spec

    def hide(*names):
        def find_spec(name, *a, **k):
            if name in ("onnx", "onnxruntime"):
                return None if name in names else object()
            return real(name, *a, **k)
        monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    return hide


@pytest.mark.parametrize("backend", [None, "auto", "eager", "inference_mode", "no-such-backend"])
def test_backends_needing_no_extra_are_not_missing(backend, without):
    without("onnx", "onnxruntime")
    assert missing_backend(backend) is None


def test_onnx_names_what_is_missing_and_the_extra(without):
    without("onnxruntime")
    assert missing_backend("onnx") == ("inference backend 'onnx' needs the [onnx] extra (onnxruntime is "
                                       "not installed): pip install 'cprpn[onnx]'")
    without("onnx", "onnxruntime")
    why = missing_backend("onnx")
    assert "(onnx and onnxruntime are not installed)" in why and "\n" not in why


def test_cli_and_bench_say_the_same(without):
    without("onnx", "onnxruntime")
    with pytest.raises(ConfigError) as e:
        check_backend("onnx", "--backend")
    assert str(e.value).startswith("--backend onnx: " + missing_backend("onnx"))
    onnx = R.BenchConfig(out="x", backend="onnx").resolved()
    assert R.unavailable_reason(R.get_method("cprpn"), onnx) == missing_backend("onnx")


def test_the_rule_imports_no_torch():
    code = ("import sys, cprpn.models, cprpn.models.backends\ncprpn.models.backends.missing_backend('onnx')\n"
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]
