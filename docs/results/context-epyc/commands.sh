#!/bin/bash
# What the policy sees: the same checkpoints evaluated with the paper's context (a prompt, then as much of the
# episode as fits) and with less of it. Run from the repository root.
set -e
# 1. One task at a time: the preset and the preset with early windows, 3 minutes of 8 x 256 tokens, 20 episodes
W=${W:-runs/lb}
for arms in preset,preset+ew; do
  .venv/bin/python bench/learnability.py --work $W --minutes 3 --seq-len 256 --precision auto --decodes median \
    --arms $arms --tasks control/Pendulum-v1 metaworld/reach-v3 metaworld/button-press-topdown-v3 \
    dmc/cartpole-balance control/LunarLander-v3
done
# ... and trained on one-timestep windows (44 tokens, 48 a step)
.venv/bin/python bench/learnability.py --work $W --minutes 3 --seq-len 44 --batch-size 48 --precision auto \
  --decodes median --arms preset --tasks metaworld/reach-v3 metaworld/button-press-topdown-v3
# each L256 run evaluated again on its current observation alone: a one-timestep window, no prompt
# (tokens per timestep: Pendulum 5, cartpole-balance 7, LunarLander 10, Meta-World 44)
for r in $W/runs/*__L256; do
  case $r in *Pendulum*) t=control/Pendulum-v1 c=5;; *cartpole-balance*) t=dmc/cartpole-balance c=7;;
    *LunarLander*) t=control/LunarLander-v3 c=10;; *reach*) t=metaworld/reach-v3 c=44;;
    *button-press*) t=metaworld/button-press-topdown-v3 c=44;; esac
  .venv/bin/gato eval --checkpoint $r --tasks $t --episodes 20 --batch 20 --seed 2000000000 --data $W/data \
    --continuous-decode median --max-context $c --prompt-tokens 0 --out $r/eval__ctx$c
done
# 2. The demo's checkpoint (make demo's demo/), its 11 tasks, 10 episodes each, four contexts
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
ev() { n=$1; shift; .venv/bin/gato eval --checkpoint demo/run --tasks $TASKS --episodes 10 --data demo/data \
  --out demo/eval_$n --batch 32 --envs-per-worker 4 --seed 2000000000 --precision auto "$@"; }
ev paper  # the paper's context, what the demo ran before: a prompt of max_context / 2 = 256 tokens, then the episode
ev h0 --history-steps 0
ev h0np --history-steps 0 --prompt-tokens 0
ev cand --prompt-tokens 0 --history-steps 'babyai/*=0' 'control/*=0' 'metaworld/*=0'  # what make demo runs now
