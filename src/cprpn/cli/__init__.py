"""The ``cprpn`` command: a thin dispatcher; each subcommand lives in its own small module.

Exit status of every command (documented in the README): 0 success, 1 bad input (a usage error
from the parser included: unknown option, bad choice, missing argument), 3 no path (``plan``,
``demo``: none exists, ``no_path``, or none was found inside the planner's restriction or before
the stop condition fired, ``not_found`` / ``timeout``), 130 interrupted (Ctrl-C at any moment,
also while the parser is being built or a command's modules load). Bad input prints one line
``cprpn COMMAND: error: ...`` (no usage block, never a traceback); an interruption prints one
line ``cprpn COMMAND: interrupted``.

Start-up stays light: building the parser imports only these small modules; a subcommand's
options (whose help texts quote defaults from heavy modules) are added when that subcommand is
first used (``CprpnArgumentParser(fill=...)``), and each command imports torch, OMPL or the numba
kernels inside its own function. ``cprpn --help`` therefore loads none of them.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path

from cprpn.errors import ConfigError, CprpnError

EXIT_OK, EXIT_BAD_INPUT, EXIT_NO_PATH, EXIT_INTERRUPTED = 0, 1, 3, 130

# Each module defines ``register(subparsers)`` adding its subcommands; the parser's ``func``
# default receives the parsed args and returns an exit code.
COMMAND_MODULES = [
    "cprpn.cli.maps_cmd",     # generate-maps, inflate/convert
    "cprpn.cli.data_cmd",     # build-dataset, show
    "cprpn.cli.plan_cmd",     # plan
    "cprpn.cli.train_cmd",    # train
    "cprpn.cli.baselines_cmd",  # train-baseline, export-baseline (UNet, MPT, MPNet)
    "cprpn.cli.demo_cmd",     # demo
    "cprpn.cli.bench_cmd",    # bench
    "cprpn.cli.serve_cmd",    # serve (HTTP service + viewer; [serve] extra)
    "cprpn.cli.ros_cmd",      # ros (ROS 2 planner node; [ros] extra)
]

# A value like "-1.5,-0.5" or "-3,4e-1": numbers separated by commas, the first one negative.
# argparse only recognises plain negative numbers ("-1.5") as values and would take this for an
# unknown option, so it is glued to the option before it ("--start=-1.5,-0.5").
_NUMBER = r"-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_NEGATIVE_LIST = re.compile(rf"^-(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?(?:,\s*{_NUMBER})+$")
_COMMAND_NAME = re.compile(r"^[a-z][a-z0-9-]*$")


def join_negative_values(argv: list[str]) -> list[str]:
    """``["--start", "-1.5,-0.5"]`` -> ``["--start=-1.5,-0.5"]``, so negative coordinates work
    as written; everything else is left alone."""
    out: list[str] = []
    for tok in argv:
        prev = out[-1] if out else ""
        if (_NEGATIVE_LIST.match(tok) and prev.startswith("--") and "=" not in prev
                and prev != "--"):
            out[-1] = f"{prev}={tok}"
        else:
            out.append(tok)
    return out


class CprpnArgumentParser(argparse.ArgumentParser):
    """ArgumentParser with cprpn's exit codes and messages (a usage error is bad input: exit 1,
    one line naming the (sub)command, no usage block), negative X,Y values accepted after an
    option, and options added on first use.

    ``fill(parser)``, when given, adds the parser's options and description the first time
    anything reads its option list (parsing, help, introspection): registering a subcommand then
    costs nothing, and only the command that runs imports what its help texts quote.
    """

    def __init__(self, *args, fill: Callable[[argparse.ArgumentParser], None] | None = None,
                 **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._fill = fill

    @property
    def _actions(self) -> list:  # every argparse path reads the options through this list
        fill = self.__dict__.get("_fill")
        if fill is not None:
            self._fill = None
            fill(self)
        return self.__dict__["_action_list"]

    @_actions.setter
    def _actions(self, value: list) -> None:
        self.__dict__["_action_list"] = value

    def parse_known_args(self, args=None, namespace=None):
        args = sys.argv[1:] if args is None else list(args)
        return super().parse_known_args(join_negative_values(args), namespace)

    def parse_args(self, args=None, namespace=None):
        ns, extra = self.parse_known_args(args, namespace)
        if extra:  # named by the subcommand that was given them, not by the top-level parser
            command_parser(self, ns).error(f"unrecognized arguments: {' '.join(extra)}")
        return ns

    def error(self, message: str):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def command_parser(parser: argparse.ArgumentParser, ns: argparse.Namespace) -> argparse.ArgumentParser:
    """The innermost (sub)parser ``ns`` was parsed by (``cprpn bench merge`` for a merge)."""
    while True:
        sub = next((a for a in parser._actions if isinstance(a, argparse._SubParsersAction)), None)
        name = getattr(ns, sub.dest, None) if sub is not None else None
        if name not in getattr(sub, "choices", {}):
            return parser
        parser = sub.choices[name]


def output_file(path: str | Path, option: str) -> Path:
    """``path`` as a file to write, checked before any work is done: ConfigError when it is an
    existing folder, when a part of its parent is an existing file, or when the folder that
    would hold it cannot be written (a probe file is created and removed there)."""
    import tempfile

    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{option} {p} is a folder; give a file name (e.g. {p / 'out'}{p.suffix})")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{option} {p}: {parent} is a file, not a folder")
            try:
                with tempfile.TemporaryFile(dir=parent):
                    pass
            except OSError as e:
                raise ConfigError(f"{option} {p}: cannot write into {parent} "
                                  f"({e.strerror or type(e).__name__})") from None
            break
    return p


def check_backend(name: str | None, option: str = "--backend") -> str | None:
    """``name`` when its inference backend can run here, else ConfigError naming ``option`` and
    the extra to install (the rule: :func:`cprpn.models.backends.missing_backend`; an unknown
    name is left to the inference session's check)."""
    from cprpn.models.backends import missing_backend

    why = missing_backend(name)
    if why is not None:
        raise ConfigError(f"{option} {name}: {why}, or use {option} auto")
    return name


def build_parser() -> argparse.ArgumentParser:
    """The whole ``cprpn`` parser; light: subcommands add their options on first use."""
    parser = CprpnArgumentParser(
        prog="cprpn",
        description="Plan robot paths by predicting the corridor that holds the optimal path "
                    "(CP-RPN), then planning inside it.",
        epilog="Exit status: 0 success, 1 bad input (including usage errors), 3 no path "
               "(plan, demo), 130 interrupted.",
    )
    from cprpn import __version__
    parser.add_argument("--version", action="version", version=f"cprpn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=CprpnArgumentParser)
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # subcommand not built yet
                continue
            raise
        mod.register(sub)
    return parser


def _command_of(argv: list[str]) -> str:
    """The command word of ``argv`` (its first non-option token), for messages written before
    (or without) a parsed namespace: "cprpn plan", or "cprpn" when there is none."""
    word = next((a for a in argv if not a.startswith("-")), None)
    return f"cprpn {word}" if word and _COMMAND_NAME.match(word) else "cprpn"


def main(argv: list[str] | None = None) -> int:
    """Run one command; every path out of here is one of the documented exit codes."""
    started = time.perf_counter()  # commands report their one-time loading from here
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = _command_of(argv)
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return EXIT_BAD_INPUT
        prog = f"cprpn {args.command}"
        args.started = started
        return int(args.func(args) or 0)
    except (CprpnError, OSError) as e:  # bad input, or a file that cannot be read or written
        print(f"{prog}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
