#!/bin/bash
# Sokoban 6x6 at the demo's per-task budget: alone, beside BabyAI GoToLocal, and with 10x / 100x the levels.
# Run from the repository root after make demo (demo/data). Each run: tiny, 4 x 512 tokens, zeroed action inputs,
# the demo's learning rate and cosine over a fixed number of steps; 20 episodes on unseen seeds (2,000,000,000 + i).
set -e
D=demo/data
SOK=sokoban/Sokoban-6x6-1box
run() {  # NAME STEPS DATA-DIRS...
  local name=$1 steps=$2; shift 2
  .venv/bin/gato train --preset tiny --data "$@" --seed 0 --tokenizer $D/tokenizer/tokenizer.model --log-every 50 \
    --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --zero-action-inputs --out runs/sok/$name \
    --steps $steps --save-every 1000 --no-progress
  .venv/bin/gato eval --checkpoint runs/sok/$name --tasks $SOK --episodes 20 --data $D --out runs/sok/$name/eval \
    --batch 20 --seed 2000000000 --precision auto
}
for n in 400 4000; do
  .venv/bin/gato collect $SOK --episodes $n --seed 0 --random-episodes 20 --out runs/sok/levels$n --workers 2 --no-progress
done
# held-out demonstrations (the evaluation's seeds) for teacher-forced accuracy on unseen levels
.venv/bin/gato collect $SOK --episodes 20 --seed 2000000000 --out runs/sok/heldout --workers 1 --no-progress
run alone40 600 $D/sokoban__Sokoban-6x6-1box                                   # 600 x 4 = 2,400 Sokoban windows
run with_babyai 1200 $D/sokoban__Sokoban-6x6-1box $D/babyai__BabyAI-GoToLocal-v0   # half of 1,200 x 4: the same
run alone400 600 runs/sok/levels400/sokoban__Sokoban-6x6-1box
run alone4000 600 runs/sok/levels4000/sokoban__Sokoban-6x6-1box
for name in alone40 alone400 alone4000; do
  .venv/bin/python bench/on_policy_agreement.py --checkpoint runs/sok/$name --data runs/sok/heldout --tasks "$SOK" \
    --episodes 8 --no-progress | tail -1 > runs/sok/$name/heldout_agreement.json
done
.venv/bin/python bench/on_policy_agreement.py --checkpoint runs/sok/alone40 --data $D/sokoban__Sokoban-6x6-1box \
  --tasks "$SOK" --episodes 8 --no-progress | tail -1 > runs/sok/alone40/train_agreement.json
