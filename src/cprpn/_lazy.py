"""Lazy re-exports for package ``__init__`` files (PEP 562).

Why: ``import cprpn`` (and its sub-packages) must stay light — ``cprpn --help`` imports them and
must not pull in torch, OpenCV or numba. A name is imported from its module on first use.
"""
from __future__ import annotations

import importlib
from collections.abc import Callable


def lazy_exports(package: str, exports: dict[str, str], namespace: dict
                 ) -> tuple[Callable[[str], object], Callable[[], list[str]]]:
    """(``__getattr__``, ``__dir__``) for ``package`` whose ``exports`` map a name to the module it
    lives in ("cprpn.x.y", or a submodule name relative to the package); the first lookup stores
    the value in the package's ``namespace``."""
    def __getattr__(name: str):
        if name in exports:
            module = exports[name]
            value = getattr(importlib.import_module(module if module.startswith("cprpn.") else f"{package}.{module}"),
                            name)
            namespace[name] = value
            return value
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))
    return __getattr__, __dir__
