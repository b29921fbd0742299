#!/bin/bash
# Table I/II equal-budget runs (issue 12): every learned baseline and every Table II variant, one after another, each with the
# same budget of B minutes of training on the same data (dense forests, the 240² / ~0.1 m view).
set -u
cd "$(dirname "$0")/.."
# run inside the environment cprpn is installed in; B=minutes per model (default 7)
# data: cprpn build-dataset --out data/v3-dense --n-envs 320 --split train --workers 2
B=${B:-7}
DATA=data/v3-dense
for b in unet mpt mpnet; do
  echo "== $b $(date +%T)"
  cprpn train-baseline $b --data $DATA --out runs/b12-$b --max-minutes $B --threads 2 --seed 0 \
    --export runs/b12-$b/export.pt || echo "FAILED $b"
done
common="--data $DATA --batch-size 8 --epochs 20 --lr 1e-3 --warmup 50 --schedule invsqrt --class-weight 1 3 \
  --net-scale 2 2.75 --net-size 240 --threads 2 --max-minutes $B --checkpoint-every 100 --seed 0 --no-progress"
for v in "full:cpu:" "no-losses:cpu:--no-conn --no-topo" "no-dat:cpu-global:--no-conn --no-topo" "no-deconv:cpu-bilinear:"; do
  IFS=: read name model flags <<< "$v"
  echo "== t2-$name $(date +%T)"
  cprpn train --out runs/t2-$name --model $model $flags $common || echo "FAILED t2-$name"
  python benchmarks/ship_weights.py --ckpt runs/t2-$name/last.pt --out runs/t2-$name/prov.pt --provisional --max-input-side 320
done
# the files that ship (and that the README's Table I/II command reads)
mkdir -p src/cprpn/weights/baselines src/cprpn/weights/ablations
for b in unet mpt mpnet; do cp runs/b12-$b/export.pt src/cprpn/weights/baselines/$b.pt; done
for v in full:full no-losses:no-aux no-dat:no-dat-no-aux no-deconv:no-deconv; do
  IFS=: read run key <<< "$v"
  python benchmarks/ship_weights.py --ckpt runs/t2-$run/last.pt --out src/cprpn/weights/ablations/$key.pt \
    --provisional --half --max-input-side 320
done
echo "== done $(date +%T)"
