"""Turn a training checkpoint into the weights the package ships, with its region rule.

Reads a run's ``last.pt``/``best.pt`` and the JSON that ``eval_model.py --val-data ... --json`` wrote
for it, picks the region rule (a fixed threshold or a connecting-threshold range) with the
smallest mean region among those whose planner success without the full-map rung is at least
``--min-success`` on the validation problems, and writes a slim checkpoint (weights, config,
training summary; the rule and the whole sweep in the typed ``planning`` field, see
cprpn.planning.predictor.PlanningMeta; no optimiser state) atomically.

    python benchmarks/ship_weights.py --ckpt runs/cpu-v2/last.pt --eval out/eval_val_v2.json \
        --out src/cprpn/weights/cprpn_cpu.pt --min-success 97
"""
from __future__ import annotations

import argparse
import json

from cprpn.models.checkpoint import load_checkpoint, model_from_checkpoint, save_checkpoint
from cprpn.planning.predictor import (DEFAULT_MAX_COARSENING, DEFAULT_MAX_INPUT_SIDE, DEFAULT_VIEW_GROWTH, PlanningMeta,
                                      trained_resolution_m)
from cprpn.planning.region_rule import rule_from_dict

_SWEEP_KEYS = ("connectivity_pct", "in_region_pct", "no_full_map_pct", "region_mean_px",
               "ratio_median", "threshold_median")


def pick_rule(sweep: dict, min_success: float) -> str:
    """Label of the smallest-region rule meeting ``min_success`` (else the most successful)."""
    ok = [k for k, v in sweep.items() if v["no_full_map_pct"] >= min_success]
    if ok:
        return min(ok, key=lambda k: sweep[k]["region_mean_px"])
    return max(sweep, key=lambda k: (sweep[k]["no_full_map_pct"], -sweep[k]["region_mean_px"]))


def _resolution(ck: dict) -> float:
    """The network's metres per pixel, from the run's --net-scale."""
    return trained_resolution_m(((ck.get("extra") or {}).get("train_config") or {}).get("net_scale"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ckpt", required=True, help="training checkpoint (last.pt / best.pt)")
    ap.add_argument("--eval", help="eval_model.py --val-data JSON for this checkpoint (required unless "
                    "--provisional)")
    ap.add_argument("--provisional", action="store_true",
                    help="no sweep yet: write the run's view (resolution, input cap) with the default "
                         "region rule, so eval_model.py shows the network the view it trained on")
    ap.add_argument("--out", required=True, help="slim checkpoint to write")
    ap.add_argument("--min-success", type=float, default=97.0,
                    help="validation success without the full-map rung the rule must keep (%%)")
    ap.add_argument("--rule", help="use this rule label from the sweep instead of picking one")
    ap.add_argument("--view-growth", type=float, default=DEFAULT_VIEW_GROWTH,
                    help="growth of the view's side with the map's beyond a training-size map "
                         "(PlanningMeta.view_growth; 1 = linear up to the cap)")
    ap.add_argument("--max-input-side", type=int, default=DEFAULT_MAX_INPUT_SIDE,
                    help="longest side the network is shown (default %(default)s)")
    ap.add_argument("--max-coarsening", type=float, default=DEFAULT_MAX_COARSENING,
                    help="the cap never shows the map coarser than this many times the network's "
                         "m/px (PlanningMeta.max_coarsening; default: no floor)")
    ap.add_argument("--half", action="store_true",
                    help="store the weights as float16 (the Table II ablation files that ship)")
    args = ap.parse_args()

    ck = load_checkpoint(args.ckpt)
    model = model_from_checkpoint(ck, args.ckpt)
    if args.provisional:
        meta = PlanningMeta(resolution_m=_resolution(ck), max_input_side=args.max_input_side,
                            view_growth=args.view_growth, max_coarsening=args.max_coarsening)
        save_checkpoint(args.out, model, extra={"source_checkpoint": str(args.ckpt)}, planning=meta.to_dict(),
                        half=args.half)
        print(f"wrote {args.out}: provisional (resolution {meta.resolution_m:g} m/px, default rule)")
        return
    if not args.eval:
        raise SystemExit("--eval is required (or --provisional)")
    with open(args.eval) as f:
        ev = json.load(f)
    (suite, sweep), = ev["suites"].items()
    label = args.rule or pick_rule(sweep, args.min_success)
    if label not in sweep:
        raise SystemExit(f"rule {label!r} is not in {args.eval} (have {sorted(sweep)})")
    extra_in = ck.get("extra") or {}
    history = extra_in.get("history") or []
    extra = {
        "training": {
            "checkpoint": extra_in.get("kind"), "progress": extra_in.get("progress"),
            "train_config": extra_in.get("train_config"), "best_val": extra_in.get("best"),
            "validation_history": [h for h in history if h.get("kind") == "val"],
        },
        "source_checkpoint": str(args.ckpt),
    }
    selection = {
        "rule": f"smallest mean region with success without the full-map rung >= {args.min_success:g} % "
                f"on {ev['n']} {suite} problems" if not args.rule else f"chosen by hand: {label}",
        "chosen": label,
        "sweep": {k: {m: v[m] for m in _SWEEP_KEYS if m in v} for k, v in sweep.items()},
    }
    meta = PlanningMeta(resolution_m=_resolution(ck), max_input_side=args.max_input_side,
                        view_growth=args.view_growth, max_coarsening=args.max_coarsening,
                        region_rule=rule_from_dict(sweep[label]["rule"]), rule_selection=selection)
    save_checkpoint(args.out, model, extra=extra, planning=meta.to_dict(), half=args.half)
    s = sweep[label]
    print(f"wrote {args.out}: rule {label}; validation conn {s['connectivity_pct']:.1f} %, "
          f"no-full-map {s['no_full_map_pct']:.1f} %, region {s['region_mean_px']:.0f} px")


if __name__ == "__main__":
    main()
