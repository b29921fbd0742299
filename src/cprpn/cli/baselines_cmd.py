"""``cprpn train-baseline`` and ``cprpn export-baseline``: train the learned baselines of
Table I (UNet-RRT*, MPT, MPNet) on cprpn datasets, and write their shippable weights."""
from __future__ import annotations

import argparse
from pathlib import Path

from cprpn.errors import ConfigError

# flag dest -> BaselineTrainConfig field (run-control flags may change on --resume)
_FIELDS = ("data", "val_data", "max_minutes", "max_steps", "batch_size", "lr", "seed", "threads",
           "workers", "checkpoint_minutes", "log_every", "max_val_samples", "eval_at",
           "eval_problems", "plateau_from", "plateau_gain")


def register(subparsers: argparse._SubParsersAction) -> None:
    subparsers.add_parser(
        "train-baseline", help="train (or resume) a learned baseline: unet, mpt or mpnet",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        argument_default=argparse.SUPPRESS,  # unset flags stay absent: --resume keeps saved values
        fill=train_arguments)
    e = subparsers.add_parser(
        "export-baseline", help="write a baseline run's shippable weights",
        description="Write the weights, config, trained view and budget of a train-baseline "
                    "run (its last.pt) as a baseline checkpoint the planners load.",
        epilog="Exit status: 0 written, 1 bad input.")
    e.add_argument("run", metavar="RUN", help="run folder (or its last.pt)")
    e.add_argument("out", metavar="OUT.pt", help="checkpoint to write")
    e.set_defaults(func=run_export)


def train_arguments(p: argparse.ArgumentParser) -> None:
    """Options of ``cprpn train-baseline`` (added on first use: the family names live beside
    the checkpoints, which import torch)."""
    from cprpn.baselines.checkpoint import FAMILIES
    from cprpn.cli.train_cmd import add_curve_options

    p.description = ("Train a baseline of Table I on datasets made by `cprpn build-dataset`, on "
                     "the same 240 px / ~0.1 m view CP-RPN trains on, with the family's own "
                     "recipe (see cprpn.baselines.<NAME>), for a budget of --max-minutes.")
    p.epilog = ("The run folder gets config.json, last.pt (resumable), log.jsonl and summary.json.\n"
                "Budget: --max-minutes is the run's total (resumes add up); minutes, CPU minutes,\n"
                "steps and samples seen are recorded in last.pt and in the exported weights.\n"
                "Resume exactly: cprpn train-baseline NAME --out RUN --resume [--max-minutes M]\n"
                "Learning curve (the budgeted protocol): --eval-at 7,15,30,45 evaluates at those training minutes\n"
                "on the first --eval-problems validation problems (UNet/MPT: in-mask success of\n"
                "the masked RRT*; MPNet: neural-only success) into RUN/curve.jsonl, once per mark;\n"
                "--plateau-from 30 ends the run there on a plateau (< --plateau-gain points gained\n"
                "between each of the last two pairs of evaluations, metric > 0).\n"
                "Ship: cprpn export-baseline RUN src/cprpn/weights/baselines/NAME.pt\n"
                "Exit status: 0 done, 1 bad input, 128+N stopped by signal N (last.pt saved).")
    p.add_argument("name", choices=list(FAMILIES), metavar="NAME",
                   help=f"baseline family ({', '.join(FAMILIES)})")
    p.add_argument("--data", nargs="+", metavar="DIR", help="training dataset folder(s)")
    p.add_argument("--val-data", nargs="+", metavar="DIR",
                   help="validation folder(s): loss at every checkpoint")
    p.add_argument("--out", metavar="RUN", required=True, help="run folder")
    p.add_argument("--max-minutes", type=float, metavar="M",
                   help="total training budget in minutes (default 60)")
    p.add_argument("--max-steps", type=int, metavar="N", help="stop after N steps in total")
    p.add_argument("--batch-size", type=int, metavar="N", help="samples per step (default: recipe, 8)")
    p.add_argument("--lr", type=float, metavar="X", help="peak learning rate (default: recipe)")
    p.add_argument("--seed", type=int, metavar="N", help="seed of everything (default 0)")
    p.add_argument("--resume", action="store_true", help="continue RUN from last.pt")
    p.add_argument("--threads", type=int, metavar="N", help="torch threads (default: torch's)")
    p.add_argument("--workers", type=int, metavar="N", help="DataLoader workers (default 0)")
    p.add_argument("--size", choices=["default", "tiny"],
                   help="model size: the CPU default, or tiny (smoke tests)")
    p.add_argument("--checkpoint-minutes", type=float, metavar="M",
                   help="write last.pt at least every M minutes (default 5)")
    p.add_argument("--log-every", type=int, metavar="N", help="steps per log record (default 10)")
    p.add_argument("--max-val-samples", type=int, metavar="N",
                   help="validation samples per checkpoint (default 64)")
    add_curve_options(p, "the method's metric (in-mask or neural-only success)")
    p.add_argument("--export", metavar="OUT.pt", help="also export the weights when done")
    p.set_defaults(func=run_train)


def config_from_args(args: argparse.Namespace):
    """BaselineTrainConfig: the run's saved config on --resume, flags given override it."""
    from cprpn.baselines.checkpoint import family_module
    from cprpn.baselines.train import CONFIG_FILE, BaselineTrainConfig

    given = vars(args)
    saved = Path(given["out"]) / CONFIG_FILE
    base: dict = {}
    if given.get("resume") and saved.is_file():
        import json
        try:
            base = json.loads(saved.read_text())
        except (OSError, ValueError) as exc:
            raise ConfigError(f"cannot read {saved}: {exc}") from None
        if base.get("name") != given["name"]:
            raise ConfigError(f"{given['out']} is a {base.get('name')!r} run, not {given['name']!r}")
    base.update(name=given["name"], out=given["out"], resume=bool(given.get("resume")))
    for key in _FIELDS:
        if key in given:
            base[key] = given[key]
    if "size" in given:
        base["model"] = dict(family_module(given["name"]).TINY_CONFIG) if given["size"] == "tiny" else {}
    if "max_minutes" not in base:
        base["max_minutes"] = 60.0
    return BaselineTrainConfig.from_dict(base)


def run_train(args: argparse.Namespace) -> int:
    from cprpn.baselines.train import export_run, train_baseline

    cfg = config_from_args(args)
    summary = train_baseline(cfg)
    if getattr(args, "export", None):
        print(f"exported {export_run(cfg.out, args.export)}")
    return 128 + int(summary["signal"]) if summary["stopped"] == "signal" else 0


def run_export(args: argparse.Namespace) -> int:
    from cprpn.baselines.train import export_run

    print(f"exported {export_run(args.run, args.out)}")
    return 0
