"""The ``cprpn`` command: a thin dispatcher; each subcommand lives in its own small module."""
from __future__ import annotations

import argparse
import importlib
import sys

from cprpn.errors import CprpnError

# Each module defines ``register(subparsers)`` adding its subcommands; the parser's ``func``
# default receives the parsed args and returns an exit code.
COMMAND_MODULES = [
    "cprpn.cli.maps_cmd",     # generate-maps, inflate/convert
    "cprpn.cli.data_cmd",     # build-dataset, show
    "cprpn.cli.plan_cmd",     # plan
    "cprpn.cli.train_cmd",    # train
    "cprpn.cli.demo_cmd",     # demo
    "cprpn.cli.bench_cmd",    # bench
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="cprpn",
        description="Plan robot paths by predicting the corridor that holds the optimal path "
                    "(CP-RPN), then planning inside it.",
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
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CprpnError as e:
        print(f"cprpn {args.command}: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"cprpn {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
