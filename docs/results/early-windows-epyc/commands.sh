#!/bin/bash
# Meta-World reach-v3 alone at about 2.5 times its per-task budget in the demo (~950 windows; here 600 steps of
# 4 x 512 tokens), with
# uniform window starts and with half the windows starting in an episode's first 64 timesteps
# (gato train --early-windows 0.5). Run from the repository root after make demo (demo/data); 20 episodes on
# unseen seeds (2,000,000,000 + i).
set -e
D=demo/data
for arm in "uniform:" "early05:--early-windows 0.5"; do
  name=${arm%%:*}; extra=${arm#*:}
  .venv/bin/gato train --preset tiny --data $D/metaworld__reach-v3 --seed 0 --tokenizer $D/tokenizer/tokenizer.model \
    --log-every 50 --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --zero-action-inputs \
    --out runs/reach_$name --steps 600 --save-every 1000 --no-progress $extra
  .venv/bin/gato eval --checkpoint runs/reach_$name --tasks metaworld/reach-v3 --episodes 20 --data $D \
    --out runs/reach_$name/eval --batch 20 --seed 2000000000 --precision auto
done
