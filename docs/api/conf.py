"""Sphinx configuration of the API reference (built by tests/test_docs.py, warnings as errors).

Build by hand: ``sphinx-build -W --keep-going -b html docs/api out/api-html``.

The pages hold no hand-written module lists that can go stale: a line ``.. cprpn-modules:: PKG``
in a page is replaced, when Sphinx reads the page, by an ``automodule`` section for PKG and
each of its submodules (found with pkgutil), and ``.. cprpn-exports::`` by the table of names
that ``import cprpn`` offers (read from ``cprpn._EXPORTS``), each linked where it is defined.
"""
from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "src"))  # document the checkout, also without `pip install .`

project = "cprpn"
author = "cprpn developers"
copyright = "cprpn developers"  # noqa: A001 (Sphinx's name)
release = version = importlib.import_module("cprpn").__version__

extensions = ["sphinx.ext.autodoc", "sphinx.ext.autosummary", "sphinx.ext.viewcode"]
exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []
nitpicky = False  # type hints name numpy / torch types this build does not link to
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True, "show-inheritance": True}
autosummary_generate = False  # the export table links to the module pages; no generated stubs

# The [ros] and [serve] extras are optional: mock them only where they are not installed, so the
# reference builds on a plain `pip install '.[test]'` and documents the real classes where it can.
_OPTIONAL = ["rclpy", "rcl_interfaces", "nav_msgs", "geometry_msgs", "std_msgs", "builtin_interfaces",
             "fastapi", "starlette", "uvicorn", "multipart", "onnxruntime", "onnx"]
autodoc_mock_imports = [m for m in _OPTIONAL if importlib.util.find_spec(m) is None]

# Internals left out of the reference (kernels and building blocks, not entry points).
SKIP_MODULES = re.compile(r"^cprpn\.models\.(layers|dat|decoder)\b")
_MODULES_LINE = re.compile(r"^\.\. cprpn-modules:: *(\S+) *$", re.M)
_EXPORTS_LINE = re.compile(r"^\.\. cprpn-exports:: *$", re.M)


def submodules(package: str) -> list[str]:
    """``package`` and its submodules (recursively), sorted, without the skipped internals."""
    pkg = importlib.import_module(package)
    names = [package]
    if hasattr(pkg, "__path__"):
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, prefix=package + ".")]
    return sorted(n for n in names if not SKIP_MODULES.match(n) and not n.endswith(".__main__"))


def _module_sections(package: str) -> str:
    out = []
    for name in submodules(package):
        is_pkg = hasattr(importlib.import_module(name), "__path__")
        out += [f"``{name}``", "~" * (len(name) + 4), "", f".. automodule:: {name}"]
        # a package's names are re-exports of its submodules: document them there, once
        out += ["   :no-members:", ""] if is_pkg else [""]
    return "\n".join(out)


def _exports_table() -> str:
    import cprpn
    rows = [".. list-table::", "   :header-rows: 1", "", "   * - ``cprpn.`` name", "     - defined in"]
    for name in sorted(cprpn._EXPORTS):
        module = getattr(getattr(cprpn, name), "__module__", None) or cprpn._EXPORTS[name]
        rows += [f"   * - ``{name}``", f"     - :py:obj:`{module}.{name}`"]
    return "\n".join(rows) + "\n"


def _expand(app, docname, source):
    text = _MODULES_LINE.sub(lambda m: _module_sections(m.group(1)), source[0])
    source[0] = _EXPORTS_LINE.sub(lambda m: _exports_table(), text)


def setup(app):
    app.connect("source-read", _expand)
