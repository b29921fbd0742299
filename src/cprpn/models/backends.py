"""Which inference backends can run here, and what installs the ones that cannot: the one home
of the rule "backend ``onnx`` needs the ``[onnx]`` extra" (the CLI, the bench and
:class:`cprpn.models.export.InferenceSession` all ask here).

Torch-free and import-free: the optional modules are looked up with ``importlib.util.find_spec``,
not imported, so a command can refuse a backend in its first milliseconds.
"""
from __future__ import annotations

import importlib.util

# what each backend needs beyond torch (the others need nothing more); and the pip extra that
# installs each optional module
BACKEND_MODULES: dict[str, tuple[str, ...]] = {"onnx": ("onnx", "onnxruntime")}
EXTRA_OF_MODULE: dict[str, str] = {"onnx": "onnx", "onnxruntime": "onnx"}


def install_hint(module: str) -> str:
    """``"; install the [EXTRA] extra: pip install 'cprpn[EXTRA]'"`` for a module an extra
    installs (a dotted name counts by its top-level package), else ``""``."""
    extra = EXTRA_OF_MODULE.get(str(module).split(".")[0])
    return f"; install the [{extra}] extra: pip install 'cprpn[{extra}]'" if extra else ""


def missing_backend(backend: str | None) -> str | None:
    """Why inference backend ``backend`` cannot run here, in one line, or None when it can as
    far as installed modules tell (``None``, ``"auto"`` and names needing no optional module:
    None; an unknown name is left to InferenceSession, which lists the valid ones)."""
    needs = BACKEND_MODULES.get(str(backend), ())
    missing = [m for m in needs if importlib.util.find_spec(m) is None]
    if not missing:
        return None
    extras = sorted({EXTRA_OF_MODULE[m] for m in missing})
    what = " and ".join(missing) + (" is" if len(missing) == 1 else " are")
    need = " and ".join(f"the [{e}] extra" for e in extras)
    how = " ".join(f"pip install 'cprpn[{e}]'" for e in extras)
    return f"inference backend {backend!r} needs {need} ({what} not installed): {how}"
