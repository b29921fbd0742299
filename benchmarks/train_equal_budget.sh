#!/bin/bash
# Table I/II at a budget where every learned method has learned (issue 21): the budgeted protocol.
#
# Every learned row (UNet, MPT, MPNet, CP-RPN full and the three Table II ablations) trains on the
# same 20,000 dense-forest samples, the same 240² / 0.1 m view and seed, one process at a time,
# with its own published recipe (MPT its Noam warm-up, MPNet its schedule; CP-RPN the recipe of
# today's equal-budget rows). Each run evaluates itself at 7, 15, 30 and 45 training minutes (and
# at its end) on the first 50 validation problems into RUNS/NAME/curve.jsonl, and ends at 45
# training minutes or, from 30 minutes on, on a plateau of its metric (summary.json: stopped,
# stop_note). Then the learning curves are drawn and Table I/II regenerated with today's command.
#
# Resumable across sessions and machines: re-running continues where it stopped (the dataset
# build skips complete shards, a run resumes from its last.pt). A run that has finished is kept in
# the repository at once — curve.jsonl and summary.json under KEEP/NAME, its weights shipped under
# src/cprpn/weights — so a fresh machine (runs/ lost) skips it and never trains it again: commit
# those files after each run. Ctrl-C / SIGTERM: the running trainer saves last.pt and the script
# stops; run it again.
#
#   bash benchmarks/train_equal_budget.sh                 # inside the environment cprpn is in
#   ONLY="mpt unet" bash benchmarks/train_equal_budget.sh  # only these runs (when unfinished)
#   (RUNS=..., DATA=..., KEEP=..., THREADS=... override the defaults below)
set -u
cd "$(dirname "$0")/.."
DATA=${DATA:-data/dense-20k}        # 800 dense forest environments x 25 pairs = 20,000 samples
RUNS=${RUNS:-runs/budget}
KEEP=${KEEP:-docs/budget-runs}      # finished runs: curve.jsonl + summary.json (committed)
THREADS=${THREADS:-2}
ONLY=${ONLY:-}
BUDGET=45                           # training minutes (evaluation, checkpoints excluded)
PROTOCOL="--eval-at 7,15,30,45 --eval-problems 50 --plateau-from 30 --plateau-gain 1"
MAX_MB=14                           # the largest shipped weights file
ALL="mpt unet mpnet full no-losses no-dat no-deconv"  # MPT first: the row furthest from working
declare -A SHIP=([unet]=baselines/unet [mpt]=baselines/mpt [mpnet]=baselines/mpnet [full]=ablations/full
                 [no-losses]=ablations/no-aux [no-dat]=ablations/no-dat-no-aux [no-deconv]=ablations/no-deconv)
declare -A VARIANT=([full]="cpu:" [no-losses]="cpu:--no-conn --no-topo"
                    [no-dat]="cpu-global:--no-conn --no-topo" [no-deconv]="cpu-bilinear:")
COMMON="--batch-size 8 --epochs 20 --lr 1e-3 --warmup 50 --schedule invsqrt --class-weight 1 3
  --net-scale 2 2.75 --net-size 240 --max-train-minutes $BUDGET --checkpoint-every 100
  --checkpoint-minutes 2 --seed 0 --no-progress"

stamp() { echo "== $* $(date '+%F %T')"; }
run() {  # run a command; stop the script when it fails or was interrupted (resume by re-running)
  "$@"; local rc=$?
  if [ $rc -ne 0 ]; then echo "stopped: exit $rc from: $*" >&2; exit $rc; fi
}
kept() { [ -f "$KEEP/$1/summary.json" ]; }
wanted() { [ -z "$ONLY" ] || [[ " $ONLY " == *" $1 "* ]]; }
summary() { python -c "import json, sys; s = json.load(open(sys.argv[1])); print(s.get('$2'))" "$1"; }

keep() {  # a finished run: ship its weights, keep its curve and summary in the repository
  local name=$1 ship="src/cprpn/weights/${SHIP[$1]}.pt"
  if [ "$(summary "$RUNS/$name/summary.json" finished)" != True ]; then
    echo "$name has not finished ($(summary "$RUNS/$name/summary.json" stopped)); run this script again" >&2
    exit 1
  fi
  case $name in
    unet|mpt|mpnet) run cprpn export-baseline "$RUNS/$name" "$ship" ;;   # float32: 3-9 MB
    *) run python benchmarks/ship_weights.py --ckpt "$RUNS/$name/last.pt" --out "$ship" \
         --provisional --half --max-input-side 320 ;;                     # float16: ~6.5 MB
  esac
  local size; size=$(stat -c %s "$ship")
  if [ "$size" -ge $((MAX_MB * 1000 * 1000)) ]; then echo "$ship is $size bytes (>= $MAX_MB MB)" >&2; exit 1; fi
  run mkdir -p "$KEEP/$name.part"
  run cp "$RUNS/$name/curve.jsonl" "$RUNS/$name/summary.json" "$KEEP/$name.part/"
  run rm -rf -- "${KEEP:?}/$name"
  run mv "$KEEP/$name.part" "$KEEP/$name"
  stamp "kept $name: $KEEP/$name and $ship (commit them)"
}

run mkdir -p "$RUNS" "$KEEP"
# today's 7-minute tables, read by the figure for its markers before results.md is rewritten
[ -f "$KEEP/results-7min.md" ] || run cp docs/results.md "$KEEP/results-7min.md"

have_data=0
for name in $ALL; do
  if kept "$name"; then echo "$name: finished earlier, kept in $KEEP/$name"; continue; fi
  wanted "$name" || continue
  if [ $have_data = 0 ]; then
    stamp "dataset $DATA"
    run cprpn build-dataset --out "$DATA" --n-envs 800 --split train --workers 2 --no-progress
    have_data=1
  fi
  case $name in
    unet|mpt|mpnet)
      stamp "train-baseline $name"
      run cprpn train-baseline "$name" --data "$DATA" --out "$RUNS/$name" --resume --max-minutes $BUDGET \
        --threads "$THREADS" --seed 0 --checkpoint-minutes 2 $PROTOCOL ;;
    *)
      IFS=: read -r model flags <<< "${VARIANT[$name]}"
      stamp "train $name ($model $flags)"
      # shellcheck disable=SC2086  # flags and options are word lists
      run cprpn train --data "$DATA" --out "$RUNS/$name" --resume --model "$model" $flags $COMMON \
        --threads "$THREADS" $PROTOCOL ;;
  esac
  keep "$name"
done

for name in $ALL; do  # the figure and the tables need every run
  kept "$name" || { echo "not every run has finished yet (next: $name); run this script again"; exit 0; }
done
for name in $ALL; do echo "$name: $(summary "$KEEP/$name/summary.json" stop_note)"; done

stamp "learning curves"
run python benchmarks/learning_curves.py --runs "$KEEP" --results "$KEEP/results-7min.md" \
  --out docs/learning_curves.png

stamp "Table I / II"
run cprpn bench --suite dense --n 50 --workers 1 --time-limit 5 --out out/bench-table1 --fresh --methods cprpn \
  rrtstar informed-rrtstar unet-rrtstar mpt-rrtstar mpt-irrtstar mpt-rrtstar-ee mpnet mpnet-neural anyangle astar \
  --ablation full=src/cprpn/weights/ablations/full.pt no-aux=src/cprpn/weights/ablations/no-aux.pt \
  no-dat-no-aux=src/cprpn/weights/ablations/no-dat-no-aux.pt no-deconv=src/cprpn/weights/ablations/no-deconv.pt
mkdir -p docs/bench-table1
for f in out/bench-table1/report/*; do  # the report as docs/bench-table1 holds it (no results.jsonl)
  case "$f" in *results.jsonl) ;; *) cp "$f" docs/bench-table1/ ;; esac
done
stamp "done: update README / docs/results.md rows from docs/bench-table1/table1.md and table2.md"
