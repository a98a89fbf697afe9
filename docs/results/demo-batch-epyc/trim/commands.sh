#!/bin/bash
# tiny on Meta-World reach alone (make demo's 40 episodes), whole episodes against episodes cut 30 steps after the
# reward first reaches 90% of its maximum (trim.py), the same 700 steps of 8 x 256; both evaluated against the
# whole episodes' card (20 episodes on seeds 2,000,000,000 + i).
set -e
python docs/results/demo-batch-epyc/trim/trim.py demo/data/metaworld__reach-v3 runs/trim30/metaworld__reach-v3 30
for arm in full trim30; do
  D=demo/data/metaworld__reach-v3; [ $arm = trim30 ] && D=runs/trim30/metaworld__reach-v3
  .venv/bin/gato train --preset tiny --data $D --out runs/reach-$arm --steps 700 --seq-len 256 --num-threads 2 \
    --precision auto --no-progress --log-every 50
  .venv/bin/gato eval --checkpoint runs/reach-$arm --tasks metaworld/reach-v3 --episodes 20 --data demo/data \
    --out runs/reach-$arm/eval --batch 20 --envs-per-worker 4 --seed 2000000000 --precision auto
done
