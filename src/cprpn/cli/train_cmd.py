"""``cprpn train``: train or resume a CP-RPN run (thin wrapper over cprpn.train)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from cprpn.errors import ConfigError

# flag dest -> TrainConfig field, for flags whose value maps one to one
_FIELDS = {
    "data": "data", "val_data": "val_data", "out": "out", "model": "model",
    "init_weights": "init_weights",
    "batch_size": "batch_size", "epochs": "epochs", "lr": "lr", "warmup": "warmup_steps",
    "schedule": "schedule", "max_steps": "max_steps", "max_minutes": "max_minutes",
    "workers": "num_workers", "seed": "seed", "threads": "threads", "device": "device",
    "lambda_conn": "lambda_conn", "lambda_topo": "lambda_topo", "topo_every": "topo_every",
    "topo_downsample": "topo_downsample", "class_weight": "class_weight",
    "net_scale": "net_scale", "net_size": "net_size",
    "checkpoint_every": "checkpoint_every_steps",
    "checkpoint_minutes": "checkpoint_every_minutes", "val_every": "val_every_steps",
    "log_every": "log_every_steps", "max_train_samples": "max_train_samples",
    "max_val_samples": "max_val_samples", "max_train_minutes": "max_train_minutes",
    "eval_at": "eval_at", "eval_problems": "eval_problems", "plateau_from": "plateau_from",
    "plateau_gain": "plateau_gain", "teacher": "teacher", "lambda_distill": "lambda_distill",
    "distill_temperature": "distill_temperature",
}
# store_true flags -> (field, value they set)
_SWITCHES = {"no_conn": ("use_conn", False), "no_topo": ("use_topo", False),
             "no_augment": ("augment", False), "amp": ("amp", True),
             "no_progress": ("progress", False), "resume": ("resume", True)}


def register(subparsers: argparse._SubParsersAction) -> None:
    S = argparse.SUPPRESS  # unset flags stay absent, so --resume keeps the run's saved values
    p = subparsers.add_parser(
        "train", help="train (or resume) the corridor-proposal network",
        formatter_class=argparse.RawDescriptionHelpFormatter, argument_default=S,
        description="Train CP-RPN on datasets made by `cprpn build-dataset` with the composite "
                    "loss CE + 1.0 L_conn + 0.05 L_topo (paper defaults).",
        epilog="The run folder gets config.json, last.pt, best.pt (best validation "
               "connectivity), metrics.csv/.jsonl, curves.png and summary.json.\n"
               "Ctrl-C or SIGTERM finishes the current step, saves last.pt and exits.\n"
               "Resume (exactly, at the next batch): cprpn train --out RUN_DIR --resume "
               "[--max-minutes M]\n"
               "On resume only run-control flags (--max-minutes, --max-steps, --workers, "
               "--threads, --device, checkpoint/log intervals, data paths, the protocol's "
               "flags) may change.\n"
               "Learning curve (the budgeted protocol): --max-train-minutes 45 --eval-at 7,15,30,45 "
               "--plateau-from 30 evaluates rung 0 and region size at those training minutes "
               "on the first --eval-problems validation problems into RUN_DIR/curve.jsonl (once "
               "per mark) and stops at 45 minutes or on a plateau from 30 on.\n"
               "Distributed: torchrun --standalone --nproc_per_node N $(which cprpn) train ... "
               "(--batch-size is per process; only rank 0 writes files).")
    g = p.add_argument_group("data and run folder")
    g.add_argument("--data", nargs="+", metavar="DIR", help="training dataset folder(s)")
    g.add_argument("--val-data", nargs="+", metavar="DIR",
                   help="validation dataset folder(s) (needed for best.pt)")
    g.add_argument("--out", metavar="RUN_DIR", required=True, help="run folder")
    g.add_argument("--model", metavar="NAME",
                   help="model config name (tiny, cpu, paper, ablations; default cpu)")
    g.add_argument("--init-weights", metavar="CKPT",
                   help="start a new run from these weights (fine-tune, e.g. the shipped cprpn_cpu.pt)")
    g.add_argument("--config", metavar="JSON", help="TrainConfig fields from a JSON file "
                   "(flags given on the command line override it)")
    g.add_argument("--resume", action="store_true",
                   help="continue RUN_DIR from last.pt (starts fresh if it has none)")
    g = p.add_argument_group("optimisation")
    g.add_argument("--batch-size", type=int, metavar="N",
                   help="samples per step per process (default 4)")
    g.add_argument("--epochs", type=int, metavar="N",
                   help="epochs; sets the LR schedule (default 14)")
    g.add_argument("--lr", type=float, metavar="X", help="peak learning rate (default 5e-4)")
    g.add_argument("--warmup", type=int, metavar="N",
                   help="warm-up steps (default min(3200, 5%% of run))")
    g.add_argument("--schedule", choices=["cosine", "invsqrt", "constant"],
                   help="decay after warm-up (default cosine)")
    g.add_argument("--seed", type=int, metavar="N", help="seed of everything (default 0)")
    g = p.add_argument_group("loss")
    g.add_argument("--no-conn", action="store_true", help="drop L_conn (ablation)")
    g.add_argument("--no-topo", action="store_true", help="drop L_topo (ablation)")
    g.add_argument("--lambda-conn", type=float, metavar="X", help="weight of L_conn (default 1.0)")
    g.add_argument("--lambda-topo", type=float, metavar="X", help="weight of L_topo (default 0.05)")
    g.add_argument("--topo-every", type=int, metavar="N", help="L_topo every N steps (default 10)")
    g.add_argument("--topo-downsample", type=int, metavar="N",
                   help="max-pool factor before persistence (default 1 = full resolution)")
    g.add_argument("--teacher", metavar="CKPT",
                   help="distil from this network (e.g. src/cprpn/weights/cprpn_cpu.pt): its "
                        "corridor probabilities become soft targets beside the ground truth")
    g.add_argument("--lambda-distill", type=float, metavar="X",
                   help="weight of the distillation term (default 1.0)")
    g.add_argument("--distill-temperature", type=float, metavar="T",
                   help="softening of both networks' logits (default 1.0)")
    g.add_argument("--class-weight", type=float, nargs=2, metavar=("BG", "CORRIDOR"),
                   help="cross-entropy class weights (default none)")
    g = p.add_argument_group("run control")
    g.add_argument("--max-steps", type=int, metavar="N", help="stop after this many steps in total")
    g.add_argument("--max-minutes", type=float, metavar="M",
                   help="stop (saving last.pt) after this many minutes of this invocation")
    g.add_argument("--max-train-minutes", type=float, metavar="M",
                   help="stop once the run's training steps took M wall minutes in total "
                        "(resumes add up; validation, checkpoints, evaluations excluded)")
    g.add_argument("--workers", type=int, metavar="N",
                   help="DataLoader worker processes (default 0)")
    g.add_argument("--threads", type=int, metavar="N",
                   help="torch threads per process (default: torch's)")
    g.add_argument("--device", choices=["auto", "cpu", "cuda"], help="default auto")
    g.add_argument("--amp", action="store_true", help="bfloat16 autocast (CUDA only)")
    g.add_argument("--no-augment", action="store_true", help="no flips / quarter turns")
    g.add_argument("--net-scale", type=float, nargs=2, metavar=("LO", "HI"),
                   help="train on the network's view of the maps: downsampled by k ~ U[LO, HI] "
                        "(validation at LO), as the predictor shows maps (default: native)")
    g.add_argument("--net-size", type=int, metavar="PX",
                   help="pad/crop the downsampled views to PX x PX (needed with --net-scale)")
    g.add_argument("--checkpoint-every", type=int, metavar="N",
                   help="write last.pt every N steps (500)")
    g.add_argument("--checkpoint-minutes", type=float, metavar="M",
                   help="... and at least every M minutes (10; 0 = off)")
    g.add_argument("--val-every", type=int, metavar="N",
                   help="also validate every N steps (default: "
                   "each epoch end only)")
    g.add_argument("--log-every", type=int, metavar="N", help="train log record every N steps (20)")
    g.add_argument("--max-train-samples", type=int, metavar="N",
                   help="use the first N training samples")
    g.add_argument("--max-val-samples", type=int, metavar="N",
                   help="validate on the first N samples")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_curve_options(p.add_argument_group("learning curve (the budgeted protocol)"),
                      "rung 0 and region size")
    p.set_defaults(func=run)


def add_curve_options(g, metric: str) -> None:
    """The budgeted protocol's options, one definition for ``train`` and ``train-baseline``
    (``metric``: what the evaluations measure, for the help)."""
    g.add_argument("--eval-at", type=_marks, metavar="M,M,...",
                   help=f"evaluate {metric} at these training minutes into RUN_DIR/curve.jsonl "
                        "(e.g. 7,15,30,45)")
    g.add_argument("--eval-problems", type=int, metavar="N",
                   help="validation problems per evaluation (default 50)")
    g.add_argument("--plateau-from", type=float, metavar="M",
                   help=f"stop on a plateau of {metric.split(' and ')[0]}, not before M training minutes")
    g.add_argument("--plateau-gain", type=float, metavar="P",
                   help="a plateau: less than P points gained between each of the last two "
                        "pairs of evaluations (default 1)")


def _marks(text: str) -> list[float]:
    """``--eval-at`` value: minutes separated by commas."""
    from cprpn.train.curve import parse_marks

    try:
        return parse_marks(text)
    except ConfigError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def config_from_args(args: argparse.Namespace):
    """TrainConfig from parsed flags: saved run config on --resume, else --config/defaults;
    flags given explicitly override either."""
    from cprpn.train import CONFIG_FILE, TrainConfig, load_run_config

    given = vars(args)
    base: dict = {}
    if given.get("resume") and (Path(given["out"]) / CONFIG_FILE).is_file():
        base = load_run_config(given["out"]).to_dict()
    elif given.get("config"):
        path = Path(given["config"])
        try:
            base = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ConfigError(f"cannot read --config {path}: {exc}") from exc
        if not isinstance(base, dict):
            raise ConfigError(f"--config {path} must hold a JSON object")
    for flag, name in _FIELDS.items():
        if flag in given:
            base[name] = given[flag]
    for flag, (name, value) in _SWITCHES.items():
        if given.get(flag):
            base[name] = value
    if not given.get("resume"):
        base["resume"] = False
    cfg = TrainConfig.from_dict(base)
    if not cfg.data:
        raise ConfigError("--data is required (unless resuming a run folder that has it)")
    return cfg


def run(args: argparse.Namespace) -> int:
    from cprpn.train import train

    cfg = config_from_args(args)
    summary = train(cfg)
    # 128 + signal number is the shell's convention for "stopped by a signal"; the checkpoint
    # is complete either way.
    return 128 + int(summary["signal"]) if summary["stopped"] == "signal" else 0
