"""Fast inference for a trained CP-RPN: pick a backend, feed numpy, get corridor probabilities.

Backends (all compute the same function; benchmarks/bench_inference.py times them):

- ``eager``: the module under ``torch.no_grad``.
- ``inference_mode``: the module under ``torch.inference_mode``.
- ``channels_last``: inference mode on a copy of the module whose weights are in channels-last
  memory too (the activations always are, see ``CPRPN.forward_padded``).
- ``torchscript``: ``torch.jit.trace`` + ``torch.jit.freeze`` (folds BatchNorm into convs),
  one trace per padded input shape.
- ``compile``: ``torch.compile`` (inductor; needs a C++ compiler, slow first call).
- ``onnx``: legacy ``torch.onnx.export`` (opset 17) run by onnxruntime's CPU provider, one export
  per padded input shape, cached on disk under a key made of the weights' hash and the shape.

Traced/exported graphs have the padded input size baked in (the neighbourhood-attention masks
depend on it), which is why they are built lazily per shape; maps of one size reuse one graph.
All backends but ``eager`` and ``inference_mode`` snapshot the weights when first used.

Measured by ``benchmarks/bench_inference.py --configs cpu cpu-fast`` ("cpu" config, 1x2x480x480,
2 threads, 20 interleaved runs, median ms; this 2-core VM's speed drifts by up to 2x with
hypervisor steal, so compare rows of one run only):

    backend          run A (steal 4 %)   run B (quiet, 07:46)
    eager            117.1               (135.1, inflated by ORT spinning, since fixed)
    inference_mode   107.7                93.8
    channels_last    106.4                90.2
    torchscript      111.0                97.4
    onnx             346.2               283.4   (ORT: GridSample 80 ms, Transpose 79 ms)
    compile          1.37x inference_mode in its own process (graph compiled in 11-60 s)

channels_last was the fastest in every run (1-5 % ahead of inference_mode, within noise, but
consistently), so it is ``AUTO_BACKEND``; inference_mode is the fallback.

``fastest`` measures instead of assuming: on a new padded input shape it builds
``channels_last`` and, with onnxruntime installed (the ``[onnx]`` extra), ``onnx``, times each
(best of ``AUTO_TRIALS`` after a warm call) and keeps the faster for that shape (``chosen``
records which). Small
networks on small views are dominated by per-operator overhead, which ONNX Runtime's fused graph
removes: the shipped ``nano`` network at 128² takes 9.0 ms in channels_last and 3.5 ms in ONNX
Runtime (1 thread), while from 256² on channels_last wins (13.9 vs 20.7 ms; ORT's GridSample).
The export is cached on disk per (weights, shape), so only the first process on a machine pays
it (1-3 s) for a shape, every later process ~0.2 s to open the graph: meant for a long-lived
planner (a service, a ROS node, a bench) warmed on its maps, not for one-shot commands under a
deadline, which is why ``auto`` does not measure. (A background measurement was tried: a
process exiting while the export ran aborted in torch's C++ at interpreter shutdown.)
"""
from __future__ import annotations

import copy
import hashlib
import importlib
import json
import logging
import os
import tempfile
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch import nn

from cprpn.errors import ConfigError
from cprpn.fsutil import cache_dir as _cache_dir

from .backends import BACKEND_MODULES, missing_backend
from .cprpn import CPRPN, PAD_MULTIPLE
from .memory import check_inference_memory, max_inference_bytes

__all__ = ["AUTO_BACKEND", "BACKENDS", "InferenceSession", "onnx_cache_dir"]

log = logging.getLogger(__name__)

BACKENDS = ("eager", "inference_mode", "channels_last", "torchscript", "compile", "onnx")
# The fastest backend measured by benchmarks/bench_inference.py ("cpu" config, 1x2x480x480,
# 2 threads: channels_last 106.4 / 90.2 ms median vs inference_mode 107.7 / 93.8 ms in two runs;
# the module docstring has the whole table).
AUTO_BACKEND = "channels_last"
CHOOSERS = ("auto", "fastest")  # backend names that pick one of BACKENDS (falling back if needed)
AUTO_TRIALS = 3  # timed runs per backend when ``auto`` measures a new shape


def onnx_cache_dir() -> Path:
    """Where exported ONNX graphs are cached (:func:`cprpn.fsutil.cache_dir`)."""
    return _cache_dir("onnx")


def weights_hash(model: CPRPN) -> str:
    """sha256 over the config and every tensor of the state_dict (names, shapes, bytes)."""
    h = hashlib.sha256(json.dumps(model.config.to_dict(), sort_keys=True).encode())
    for name, t in model.state_dict().items():
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{tuple(t.shape)}:{t.dtype}".encode())
        h.update(t.numpy().tobytes() if t.dtype != torch.bfloat16 else t.float().numpy().tobytes())
    return h.hexdigest()[:24]


class _Padded(nn.Module):
    """What gets traced/exported: the network on an input already padded to multiples of 32."""

    def __init__(self, model: CPRPN) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.forward_padded(x)


class InferenceSession:
    """Corridor probabilities from numpy inputs with the chosen (or the fastest) backend.

    ``backend="auto"`` uses ``AUTO_BACKEND`` and falls back to ``inference_mode`` if that backend
    cannot be built here (``fallback_reason`` then says why); ``backend="fastest"`` also times
    ONNX Runtime per input shape and keeps the faster (``chosen``; module docstring). ``threads`` sets torch's (and
    onnxruntime's) intra-op threads; None keeps torch's current setting. The model is put in
    eval mode; build a new session after changing its weights (most backends snapshot them).
    ``max_bytes``: inputs whose estimated peak memory (``cprpn.models.memory``) exceeds it are
    refused with ResourceLimitError before anything is allocated; None takes
    $CPRPN_MAX_INFERENCE_BYTES, else ``memory.DEFAULT_MAX_INFERENCE_BYTES``.
    """

    def __init__(self, model: CPRPN, backend: str = "auto", *, threads: int | None = None,
                 cache_dir: str | os.PathLike | None = None,
                 max_bytes: int | str | None = None) -> None:
        if not isinstance(model, CPRPN):
            raise ConfigError(f"InferenceSession needs a CPRPN model, got {type(model).__name__}")
        if backend not in CHOOSERS and backend not in BACKENDS:
            raise ConfigError(f"unknown inference backend {backend!r}; choose auto, fastest or one of "
                              f"{', '.join(BACKENDS)}")
        self.max_bytes = max_inference_bytes(max_bytes)
        if threads is not None:
            torch.set_num_threads(int(threads))
        self.threads = torch.get_num_threads()
        self.model = model.eval()
        self.cache_dir = Path(cache_dir) if cache_dir is not None else None  # onnx only
        self.requested = backend
        self.fallback_reason: str | None = None
        self._runners: dict[tuple[int, ...], Callable[[torch.Tensor], torch.Tensor]] = {}
        self._hash: str | None = None
        self._cl_model: CPRPN | None = None
        self._compiled: Callable | None = None
        self.chosen: dict[tuple[int, ...], str] = {}  # "fastest": the measured backend per shape
        self.backend = AUTO_BACKEND if backend in CHOOSERS else backend
        if backend in CHOOSERS:
            try:
                self._check_available(self.backend)
            except Exception as exc:  # missing onnxruntime, no compiler, ...
                self._fall_back(exc)

    # ------------------------------------------------------------------ public API
    def predict_proba(self, x: np.ndarray) -> np.ndarray:
        """(2, H, W) or (B, 2, H, W) input -> (H, W) or (B, H, W) corridor-class probability."""
        arr = np.asarray(x)
        single = arr.ndim == 3
        if arr.ndim not in (3, 4) or arr.shape[-3] != self.model.config.in_chans:
            raise ConfigError(f"predict_proba expects ({self.model.config.in_chans}, H, W) or "
                              f"(B, {self.model.config.in_chans}, H, W), got {arr.shape}")
        if arr.shape[-1] < 1 or arr.shape[-2] < 1:
            raise ConfigError(f"predict_proba: empty input of shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.number) and arr.dtype != np.bool_:
            raise ConfigError(f"predict_proba expects a numeric array, got dtype {arr.dtype}")
        self.check_memory(arr.shape[-2], arr.shape[-1], 1 if single else arr.shape[0])
        t = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32))
        if single:
            t = t[None]
        h, w = t.shape[-2:]
        t = CPRPN.pad(t)
        logits = self._logits(t)[..., :h, :w]
        prob = torch.sigmoid(logits[:, 1] - logits[:, 0])  # = softmax(logits)[:, 1]
        out = prob.numpy()
        return out[0] if single else out

    def logits_padded(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (B, C, H, W) of an input whose sides are multiples of 32."""
        if x.shape[-1] % PAD_MULTIPLE or x.shape[-2] % PAD_MULTIPLE:
            raise ConfigError(f"logits_padded needs sides that are multiples of {PAD_MULTIPLE}, "
                              f"got {tuple(x.shape)}")
        self.check_memory(x.shape[-2], x.shape[-1], x.shape[0])
        return self._logits(x)

    def check_memory(self, h: int, w: int, batch: int = 1) -> int:
        """Estimated peak bytes of a forward on (batch, C, h, w); ResourceLimitError (one line,
        naming the estimate, the limit and how to raise it) when above ``max_bytes``."""
        return check_inference_memory(self.model.config, h, w, batch, self.max_bytes)

    def _logits(self, x: torch.Tensor) -> torch.Tensor:
        """logits_padded without the checks (the callers made them)."""
        key = tuple(x.shape)
        runner = self._runners.get(key)
        if runner is None:
            try:
                runner = self._build(self.backend, x)
            except Exception as exc:
                if self.requested not in CHOOSERS:
                    raise
                self._fall_back(exc)
                runner = self._build(self.backend, x)
            if self.requested == "fastest":
                runner = self._fastest(tuple(x.shape), runner)
            self._runners[key] = runner
        return runner(x)

    def _fastest(self, key: tuple[int, ...], base: Callable[[torch.Tensor], torch.Tensor]
                 ) -> Callable[[torch.Tensor], torch.Tensor]:
        """``fastest``: ``base`` (the session's backend: AUTO_BACKEND, or its fallback) or ONNX
        Runtime on ``key``'s shape, whichever times faster now (``chosen`` records it); ``base``
        without onnxruntime or when the export fails."""
        self.chosen[key] = self.backend
        if not _has_onnxruntime():
            return base
        x = torch.zeros(key)
        try:
            ort = self._build("onnx", x)
        except Exception as exc:  # an operator the exporter cannot write, a full disk, ...
            log.info("fastest: onnx unavailable for %s (%s); keeping %s", key, exc, self.backend)
            return base
        if _best_time(ort, x) < _best_time(base, x):
            self.chosen[key] = "onnx"
            return ort
        return base

    # ------------------------------------------------------------------ backends
    def _fall_back(self, exc: BaseException) -> None:
        self.fallback_reason = f"{self.backend}: {type(exc).__name__}: {exc}"[:500]
        log.info("inference backend %s unavailable, using inference_mode (%s)",
                 self.backend, self.fallback_reason)
        self.backend = "inference_mode"
        self._runners.clear()

    @staticmethod
    def _check_available(backend: str) -> None:
        for module in BACKEND_MODULES.get(backend, ()):  # imported, not found: catches broken installs
            importlib.import_module(module)

    def _build(self, backend: str, x: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        model = self.model
        if backend == "eager":
            def run(t: torch.Tensor) -> torch.Tensor:
                with torch.no_grad():
                    return model.forward_padded(t)
            return run
        if backend == "inference_mode":
            def run(t: torch.Tensor) -> torch.Tensor:
                with torch.inference_mode():
                    return model.forward_padded(t)
            return run
        if backend == "channels_last":
            if self._cl_model is None:
                self._cl_model = copy.deepcopy(model).to(memory_format=torch.channels_last)
            cl = self._cl_model

            def run(t: torch.Tensor) -> torch.Tensor:
                with torch.inference_mode():
                    return cl.forward_padded(t.contiguous(memory_format=torch.channels_last))
            return run
        if backend == "torchscript":
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore")
                traced = torch.jit.trace(_Padded(copy.deepcopy(model)).eval(), x,
                                         check_trace=False)
                frozen = torch.jit.freeze(traced)

            def run(t: torch.Tensor) -> torch.Tensor:
                with torch.no_grad():
                    return frozen(t)
            run(x)  # the first calls of a frozen graph optimise it; pay that here
            return run
        if backend == "compile":
            with torch.no_grad():
                model.forward_padded(x)  # fill the size-keyed mask/grid caches outside dynamo
            if self._compiled is None:
                self._compiled = torch.compile(_Padded(model).eval(), dynamic=False)
            compiled = self._compiled

            def run(t: torch.Tensor) -> torch.Tensor:
                with torch.no_grad():
                    return compiled(t)
            return run
        if backend == "onnx":
            return self._build_onnx(x)
        raise ConfigError(f"unknown inference backend {backend!r}")

    def onnx_path(self, shape: tuple[int, ...]) -> Path:
        """The cache file of the ONNX graph for one padded input shape."""
        if self._hash is None:
            self._hash = weights_hash(self.model)
        dims = "x".join(str(s) for s in shape)
        root = self.cache_dir if self.cache_dir is not None else onnx_cache_dir()
        return root / f"cprpn-{self._hash}-{dims}.onnx"

    def _build_onnx(self, x: torch.Tensor) -> Callable[[torch.Tensor], torch.Tensor]:
        import onnxruntime as ort

        path = self.onnx_path(tuple(x.shape))
        if not path.is_file():
            export_onnx(self.model, path, tuple(x.shape))
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = self.threads
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        # no busy-waiting between runs: spinning pool threads would steal the CPU from whatever
        # runs next (the region planner, or torch); measured to slow the next torch call ~35 %
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        name = sess.get_inputs()[0].name

        def run(t: torch.Tensor) -> torch.Tensor:
            out = sess.run(None, {name: t.detach().cpu().numpy().astype(np.float32, copy=False)})
            return torch.from_numpy(out[0])
        return run


def _best_time(run: Callable[[torch.Tensor], torch.Tensor], x: torch.Tensor) -> float:
    """Best of AUTO_TRIALS timed runs of ``run`` on ``x``, after a warm one."""
    run(x)
    times = []
    for _ in range(AUTO_TRIALS):
        t0 = time.perf_counter()
        run(x)
        times.append(time.perf_counter() - t0)
    return min(times)


def _has_onnxruntime() -> bool:
    """Whether backend ``onnx`` can run here (``cprpn.models.backends``' rule: found, not imported)."""
    return missing_backend("onnx") is None


def export_onnx(model: CPRPN, path: str | os.PathLike, shape: tuple[int, ...]) -> Path:
    """Export the network for one padded input ``shape`` (B, C, H, W) to ``path`` atomically."""
    path = Path(path)
    if len(shape) != 4 or shape[-1] % PAD_MULTIPLE or shape[-2] % PAD_MULTIPLE:
        raise ConfigError(f"export_onnx needs a (B, C, H, W) shape with sides multiple of "
                          f"{PAD_MULTIPLE}, got {shape}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    wrapper = _Padded(copy.deepcopy(model)).eval()
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            torch.onnx.export(wrapper, (torch.zeros(shape),), tmp, dynamo=False,
                              input_names=["input"], output_names=["logits"], opset_version=17,
                              do_constant_folding=True)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
