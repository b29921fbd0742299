"""cprpn.cli.bench_cmd and the bench package's seams: documented options, no runner<->report circle,
atomic writes only through cprpn.fsutil."""
from __future__ import annotations

import argparse
import ast
from pathlib import Path

import pytest

import cprpn.bench
from cprpn.cli import build_parser

BENCH_SRC = Path(cprpn.bench.__file__).parent


def _subparser(parser: argparse.ArgumentParser, *names: str) -> argparse.ArgumentParser:
    for name in names:
        action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = action.choices[name]
    return parser


@pytest.mark.parametrize("command", [("bench",), ("bench", "merge"), ("bench", "report")])
def test_every_bench_option_has_a_description(command: tuple[str, ...]) -> None:
    parser = _subparser(build_parser(), *command)
    undocumented = [a.dest for a in parser._actions
                    if not isinstance(a, argparse._SubParsersAction) and not (a.help or "").strip()]
    assert not undocumented, f"{' '.join(command)}: options without help: {undocumented}"


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            names |= {base} | {f"{base}.{a.name}" for a in node.names}
    return names


def test_the_runner_side_never_imports_the_report() -> None:
    for name in ("runner", "store", "record", "memory"):
        found = {n for n in _imports(BENCH_SRC / f"{name}.py")
                 if n.startswith(("cprpn.bench.report", "cprpn.bench.plots"))}
        assert not found, f"cprpn.bench.{name} imports {found}"


def test_no_hand_written_replace_in_the_bench() -> None:
    for f in sorted(BENCH_SRC.glob("*.py")):
        calls = [n for n in ast.walk(ast.parse(f.read_text())) if isinstance(n, ast.Call)
                 and isinstance(n.func, ast.Attribute) and n.func.attr in ("replace", "rename")
                 and isinstance(n.func.value, ast.Name) and n.func.value.id == "os"]
        assert not calls, f"{f.name}: os.{calls[0].func.attr} at line {calls[0].lineno}; use cprpn.fsutil"
