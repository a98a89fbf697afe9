#!/bin/bash
# Sokoban in the demo's mixture: 400 levels per task instead of 40, then what Sokoban 6x6 learns alone, beside
# 7x7-2box and beside BabyAI, and on one-timestep windows. Run from the repository root after make demo (demo/data;
# M: the demo's training minutes, report.md). One run each, AMD EPYC with AVX512-BF16, bf16.
set -e
M=${M:?set M to the demo training minutes (report.md)}
mkdir -p runs/sokmix/d400
.venv/bin/gato collect sokoban/Sokoban-6x6-1box sokoban/Sokoban-7x7-2box --episodes 400 --random-episodes 20 --seed 0 \
  --out runs/sokmix/levels400 --workers 2 --no-progress
for p in demo/data/*; do  # the demo's data with the 400-level Sokoban tasks in place of its 40-level ones
  n=$(basename $p); case $n in sokoban__*) ln -sfn $PWD/runs/sokmix/levels400/$n runs/sokmix/d400/$n;; *) ln -sfn $PWD/$p runs/sokmix/d400/$n;; esac
done
# the demo's training (gato.demo.pipeline) on its clock, evaluated as the demo evaluates (against demo/data's cards)
CTX=$(.venv/bin/python -c "from gato.demo.pipeline import DEMO_CONTEXT; print(' '.join(DEMO_CONTEXT))")
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
D=runs/sokmix/d400
.venv/bin/gato train --preset tiny --data $D --seed 0 --tokenizer $D/tokenizer/tokenizer.model --log-every 5 \
  --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --domain-weights text=0.5 vision=0.5 \
  --zero-action-inputs --early-windows 0.5 --out runs/sokmix/levels400-run --steps 10000000 --schedule time \
  --max-minutes $M --save-every 100 --keep-last 10 --resume --no-progress
.venv/bin/gato eval --checkpoint runs/sokmix/levels400-run --tasks $TASKS --episodes 10 --data demo/data \
  --out runs/sokmix/levels400-run/eval --batch 32 --envs-per-worker 4 --seed 2000000000 --precision auto $CTX
# the same on the demo's own data without stochastic depth, and with 400 levels and Sokoban at 3 times the weight
for arm in "sd0 demo/data --stochastic-depth 0" "sokw3 $D --domain-weights text=0.5 vision=0.5 sokoban=3" \
  "sokw2 $D --domain-weights text=0.5 vision=0.5 sokoban=2"; do
  set -- $arm; name=$1 data=$2; shift 2
  .venv/bin/gato train --preset tiny --data $data --seed 0 --tokenizer $data/tokenizer/tokenizer.model --log-every 5 \
    --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --domain-weights text=0.5 vision=0.5 \
    --zero-action-inputs --early-windows 0.5 --out runs/sokmix/$name --steps 10000000 --schedule time \
    --max-minutes $M --save-every 100 --keep-last 10 --resume --no-progress "$@"
  .venv/bin/gato eval --checkpoint runs/sokmix/$name --tasks $TASKS --episodes 10 --data demo/data \
    --out runs/sokmix/$name/eval --batch 32 --envs-per-worker 4 --seed 2000000000 --precision auto $CTX
done
# 20 Sokoban episodes of the weighted runs, with the demo's context (no prompt) and the paper's
for name in sokw3 sokw2; do
  for ctx in paper noprompt; do
    p=""; [ $ctx = noprompt ] && p="--prompt-tokens 0"
    .venv/bin/gato eval --checkpoint runs/sokmix/$name --tasks 'sokoban/*' --episodes 20 --data demo/data --batch 40 \
      --seed 2000000000 --precision auto $p --out runs/sokmix/$name/sokoban-20-$ctx
  done
done
# the demo's weights sampled (the paper samples; gato eval's default is greedy), with and without Sokoban's history
for h in "" "--history-steps 0"; do
  .venv/bin/gato eval --checkpoint demo/run --tasks 'sokoban/*' --episodes 20 --data demo/data --batch 40 \
    --seed 2000000000 --precision auto --prompt-tokens 0 --temperature 1 $h --out "runs/sokmix/demo-t1${h:+-h0}"
done
# teacher-forced accuracy on the stored demonstrations and agreement with the planner on the policy's own states
for ck in demo/run runs/sokmix/levels400-run runs/sokmix/sokw3; do  # on the 400 levels (the first 40 the demo's)
  .venv/bin/python bench/on_policy_agreement.py --checkpoint $ck --data $D --tasks 'sokoban/*' --episodes 6 \
    --no-progress | tail -1 > $ck/sokoban_agreement.json
done
.venv/bin/python bench/on_policy_agreement.py --checkpoint demo/run --data demo/data --tasks 'sokoban/*' --episodes 6 \
  --no-progress | tail -1 > demo/run/sokoban_agreement_own_levels.json
# Sokoban 6x6 (400 levels) on 600 steps' worth of 4 x 512 windows: alone, beside 7x7-2box, beside the 3 BabyAI tasks
run() {  # NAME STEPS DATA-DIRS...
  local name=$1 steps=$2; shift 2
  .venv/bin/gato train --preset tiny --data "$@" --seed 0 --tokenizer $D/tokenizer/tokenizer.model --log-every 50 \
    --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --zero-action-inputs --early-windows 0.5 \
    --out runs/sokmix/$name --steps $steps --save-every 1000 --no-progress
  .venv/bin/python bench/on_policy_agreement.py --checkpoint runs/sokmix/$name --data $D --tasks 'sokoban/*' \
    --episodes 10 --no-progress | tail -1 > runs/sokmix/$name/sokoban_agreement.json
}
run alone66 600 $D/sokoban__Sokoban-6x6-1box
run both 1200 $D/sokoban__Sokoban-6x6-1box $D/sokoban__Sokoban-7x7-2box
run babyai66 1200 $D/sokoban__Sokoban-6x6-1box $D/babyai__BabyAI-*
# one timestep per window (38 tokens: 36 cells, the separator, the action), the same targets per step
.venv/bin/gato train --preset tiny --data $D/sokoban__Sokoban-6x6-1box --seed 0 --tokenizer $D/tokenizer/tokenizer.model \
  --log-every 50 --num-threads 2 --precision auto --seq-len 38 --batch-size 52 --zero-action-inputs \
  --out runs/sokmix/markov66 --steps 600 --save-every 1000 --no-progress
ev() {  # NAME OUT FLAGS: 20 episodes of Sokoban 6x6 on unseen seeds
  local name=$1 out=$2; shift 2
  .venv/bin/gato eval --checkpoint runs/sokmix/$name --tasks sokoban/Sokoban-6x6-1box --episodes 20 --data $D \
    --out runs/sokmix/$name/$out --batch 20 --seed 2000000000 --precision auto "$@"
}
ev alone66 ev_paper
ev alone66 ev_noprompt --prompt-tokens 0
ev alone66 ev_h0 --prompt-tokens 0 --history-steps 0
ev markov66 ev_h0 --prompt-tokens 0 --history-steps 0
