"""The ``cprpn`` command: a thin dispatcher; each subcommand lives in its own small module.

Exit status of every command (documented in the README): 0 success, 1 bad input (a usage error
from the parser included: unknown option, bad choice, missing argument), 3 no path (``plan``),
130 interrupted. Bad input prints one line ``cprpn COMMAND: error: ...``, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import re
import sys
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
    """ArgumentParser with cprpn's exit codes (a usage error is bad input: exit 1, not
    argparse's 2) and negative X,Y values accepted after an option."""

    def parse_known_args(self, args=None, namespace=None):
        args = sys.argv[1:] if args is None else list(args)
        return super().parse_known_args(join_negative_values(args), namespace)

    def error(self, message: str):
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message}\n")


def output_file(path: str | Path, option: str) -> Path:
    """``path`` as a file to write: ConfigError when it is an existing folder, or when a part of
    its parent is an existing file (checked before any work is done)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{option} {p} is a folder; give a file name (e.g. {p / 'out'}{p.suffix})")
    for parent in p.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ConfigError(f"{option} {p}: {parent} is a file, not a folder")
            break
    return p


def build_parser() -> argparse.ArgumentParser:
    parser = CprpnArgumentParser(
        prog="cprpn",
        description="Plan robot paths by predicting the corridor that holds the optimal path "
                    "(CP-RPN), then planning inside it.",
        epilog="Exit status: 0 success, 1 bad input (including usage errors), 3 no path "
               "(plan), 130 interrupted.",
    )
    from cprpn import __version__
    parser.add_argument("--version", action="version", version=f"cprpn {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # subcommand not built yet
                continue
            raise
        mod.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return int(args.func(args) or 0)
    except CprpnError as e:
        print(f"cprpn {args.command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as e:  # a file that cannot be read or written: bad input, one line
        print(f"cprpn {args.command}: error: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print(f"cprpn {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
