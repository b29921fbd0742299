#!/bin/bash
# Table I/II at a budget where every learned method has learned (issue 21): the budgeted protocol.
#
# Every learned row (UNet, MPT, MPNet, CP-RPN full and the three Table II ablations) trains on the
# same 20,000 dense-forest samples, the same 240² / 0.1 m view and seed, one process at a time,
# with its own published recipe (MPT its Noam warm-up, MPNet its schedule; CP-RPN the recipe of
# today's equal-budget rows). Each run evaluates itself at 7, 15, 30 and 45 training minutes (and
# at its end) on the first 50 validation problems into RUNS/NAME/curve.jsonl, and ends at 45
# training minutes or, from 30 minutes on, on a plateau of its metric (summary.json: stopped,
# stop_note). Then the weights are exported and shipped, the learning curves drawn and Table I/II
# regenerated with today's command.
#
# Resumable: re-running this script continues where it stopped (the dataset build skips complete
# shards, every run resumes from its last.pt, a finished run trains nothing), never restarts.
# Ctrl-C / SIGTERM: the running trainer saves last.pt and the script stops; run it again.
#
#   bash benchmarks/train_equal_budget.sh        # inside the environment cprpn is installed in
#   (RUNS=..., DATA=..., THREADS=... override the defaults below)
set -u
cd "$(dirname "$0")/.."
DATA=${DATA:-data/dense-20k}        # 800 dense forest environments x 25 pairs = 20,000 samples
RUNS=${RUNS:-runs/budget}
THREADS=${THREADS:-2}
BUDGET=45                           # training minutes (evaluation, checkpoints excluded)
PROTOCOL="--eval-at 7,15,30,45 --eval-problems 50 --plateau-from 30 --plateau-gain 1"
MAX_MB=14                           # the largest shipped weights file

stamp() { echo "== $* $(date '+%F %T')"; }
run() {  # run a command; stop the script when it fails or was interrupted (resume by re-running)
  "$@"; local rc=$?
  if [ $rc -ne 0 ]; then echo "stopped: exit $rc from: $*" >&2; exit $rc; fi
}

mkdir -p "$RUNS"
# today's 7-minute tables, read by the figure for its markers before results.md is rewritten
[ -f "$RUNS/results-7min.md" ] || run cp docs/results.md "$RUNS/results-7min.md"

stamp "dataset $DATA"
run cprpn build-dataset --out "$DATA" --n-envs 800 --split train --workers 2 --no-progress

for b in unet mpt mpnet; do
  stamp "train-baseline $b"
  run cprpn train-baseline $b --data "$DATA" --out "$RUNS/$b" --resume --max-minutes $BUDGET \
    --threads "$THREADS" --seed 0 --checkpoint-minutes 2 $PROTOCOL
done
common="--data $DATA --batch-size 8 --epochs 20 --lr 1e-3 --warmup 50 --schedule invsqrt --class-weight 1 3 \
  --net-scale 2 2.75 --net-size 240 --threads $THREADS --max-train-minutes $BUDGET --checkpoint-every 100 \
  --checkpoint-minutes 2 --seed 0 --no-progress $PROTOCOL"
for v in "full:cpu:" "no-losses:cpu:--no-conn --no-topo" "no-dat:cpu-global:--no-conn --no-topo" \
         "no-deconv:cpu-bilinear:"; do
  IFS=: read name model flags <<< "$v"
  stamp "train $name ($model $flags)"
  run cprpn train --out "$RUNS/$name" --resume --model $model $flags $common
done

# every run finished (budget or plateau), none interrupted
run python - "$RUNS" <<'EOF'
import json, sys
from pathlib import Path
runs = Path(sys.argv[1])
for name in ("unet", "mpt", "mpnet", "full", "no-losses", "no-dat", "no-deconv"):
    s = json.loads((runs / name / "summary.json").read_text())
    if not s.get("finished"):
        sys.exit(f"{name} has not finished ({s.get('stopped')}); run this script again")
    print(f"{name:10s} {s['stop_note']}")
EOF

stamp "ship weights"
mkdir -p src/cprpn/weights/baselines src/cprpn/weights/ablations
for b in unet mpt mpnet; do  # float32: 3-9 MB, under the limit
  run cprpn export-baseline "$RUNS/$b" src/cprpn/weights/baselines/$b.pt
done
for v in full:full no-losses:no-aux no-dat:no-dat-no-aux no-deconv:no-deconv; do  # float16: ~6.5 MB
  IFS=: read name key <<< "$v"
  run python benchmarks/ship_weights.py --ckpt "$RUNS/$name/last.pt" --out src/cprpn/weights/ablations/$key.pt \
    --provisional --half --max-input-side 320
done
for f in src/cprpn/weights/baselines/*.pt src/cprpn/weights/ablations/*.pt; do
  size=$(stat -c %s "$f")
  if [ "$size" -ge $((MAX_MB * 1000 * 1000)) ]; then echo "$f is $size bytes (>= $MAX_MB MB)" >&2; exit 1; fi
done

stamp "learning curves"
run python benchmarks/learning_curves.py --runs "$RUNS" --results "$RUNS/results-7min.md" \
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
