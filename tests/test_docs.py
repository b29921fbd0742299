"""The documentation holds together: the API reference builds from the docstrings with warnings
as errors, every relative link of README.md, MODEL.md and docs/*.md points at a file that
exists, and the commands and snippets in docs/*.md still match the code (``cprpn`` lines parse
with the real parser, scripts exist, Python blocks compile). README.md's own commands run in
tests/test_readme.py.
"""
from __future__ import annotations

import importlib.util
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from cprpn.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
API_SOURCES = DOCS / "api"
PAGES = [ROOT / "README.md", ROOT / "MODEL.md", *sorted(DOCS.glob("*.md"))]
ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
BUILD_TIMEOUT_S = 300


def _blocks(path: Path, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", path.read_text(encoding="utf-8"), re.S | re.M)


def _doc_commands() -> list[tuple[str, str]]:
    """(page, command) for each line of the bash blocks of docs/*.md, ``&&`` split."""
    out = []
    for page in sorted(DOCS.glob("*.md")):
        for block in _blocks(page, "bash"):
            for line in block.replace("\\\n", " ").splitlines():
                tokens = shlex.split(line, comments=True)
                while tokens:
                    cut = tokens.index("&&") if "&&" in tokens else len(tokens)
                    out.append((page.name, shlex.join(tokens[:cut])))
                    tokens = tokens[cut + 1:]
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    missing = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue  # a web address or an anchor on the same page
        path = (page.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            missing.append(target)
    assert not missing, f"{page.name}: links to missing files: {missing}"


@pytest.mark.parametrize("page,cmd", _doc_commands())
def test_doc_command_matches_the_code(page, cmd):
    argv = shlex.split(cmd)
    while ENV_ASSIGNMENT.match(argv[0]):  # VAR=value before the command
        argv.pop(0)
    if argv[0] == "cprpn":
        build_parser().parse_args(argv[1:])  # SystemExit (a failure) on an unknown option
    elif argv[0] == "python":
        assert (ROOT / argv[1]).is_file(), f"{page}: {argv[1]} does not exist"
    elif argv[:2] == ["pip", "install"]:  # the extras it names exist
        extras = re.fullmatch(r"\.(?:\[([a-z,]+)\])?", argv[-1])
        assert extras, f"{page}: {cmd!r}: install the checkout ('.' or '.[extra,...]')"
        tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
        declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
        assert set(filter(None, (extras[1] or "").split(","))) <= set(declared), cmd
    elif argv[0] == "sphinx-build":
        assert (ROOT / argv[-2] / "conf.py").is_file(), f"{page}: {argv[-2]} has no conf.py"
    else:
        pytest.fail(f"{page}: no check for {cmd!r}; add one here")


@pytest.mark.parametrize("page", sorted(DOCS.glob("*.md")), ids=lambda p: p.name)
def test_doc_python_blocks_compile(page):
    for i, code in enumerate(_blocks(page, "python")):
        compile(code, f"{page.name}[python block {i}]", "exec")


@pytest.mark.slow
def test_api_reference_builds_without_warnings(tmp_path):
    """sphinx-build -W: a docstring that does not render (bad reST, a module that no longer
    imports, a duplicate description) fails here, with Sphinx's file:line in the message."""
    if importlib.util.find_spec("sphinx") is None:
        if os.environ.get("CI") == "true":
            pytest.fail("sphinx is missing: install the [test] extra (the README's test line)")
        pytest.skip("sphinx not installed (the [test] extra)")
    cmd = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
           "-d", str(tmp_path / "doctrees"), str(API_SOURCES), str(tmp_path / "html")]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S, cwd=ROOT)
    if res.returncode != 0:
        pytest.fail(f"sphinx-build failed (fix the docstring at each file:line):\n"
                    f"{res.stderr[-8000:]}\n{res.stdout[-2000:]}", pytrace=False)
    index = (tmp_path / "html" / "planning.html").read_text(encoding="utf-8")
    assert "cprpn.planning.api.plan" in index  # the pages really hold the autodoc output
