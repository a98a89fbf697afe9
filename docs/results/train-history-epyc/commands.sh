#!/bin/bash
# The demo's recipe on make demo's data, trained for a fixed number of steps (the demo's own count, or that count
# times a measured speed-up), with EXTRA added to gato train; then the demo's evaluation (DEMO_CONTEXT, 10
# episodes a task on the evaluation seeds). Run from the repository root after make demo.
#   W=runs/h0 STEPS=11425 EXTRA="--history-steps babyai/*=0 control/*=0 metaworld/*=0" bash THIS
#   W=runs/h0_s1 STEPS=11425 SEED=1 EXTRA="--history-steps babyai/*=0 control/*=0 metaworld/*=0" bash THIS
#   W=runs/h0s256 STEPS=14100 EXTRA="--history-steps babyai/*=0 control/*=0 metaworld/*=0 --seq-len 256 --batch-size 8" bash THIS
# A step count instead of the demo's clock keeps a run comparable while other work shares the CPU.
set -e
D=${D:-demo/data}
W=${W:?set W to the run directory}
STEPS=${STEPS:?set STEPS to the demo run's step count (report.md)}
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
CTX=$(.venv/bin/python -c "from gato.demo.pipeline import DEMO_CONTEXT; print(' '.join(DEMO_CONTEXT))")
if [ ! -f $W/model.safetensors ]; then
  .venv/bin/gato train --preset tiny --data $D --seed ${SEED:-0} --tokenizer $D/tokenizer/tokenizer.model --log-every 5 \
    --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --domain-weights text=0.5 vision=0.5 \
    --zero-action-inputs --early-windows 0.5 --out $W --steps $STEPS --schedule steps --save-every 200 --keep-last 3 \
    --resume --no-progress $EXTRA 2>&1 | grep -a -v -E "WARNING: Location|it/s\]|ep/s\]|%\|" | tail -3
fi
.venv/bin/gato eval --checkpoint $W --tasks $TASKS --episodes ${EPISODES:-10} --data $D --out $W/eval --batch 32 \
  --envs-per-worker 4 --seed 2000000000 --precision auto $CTX 2>&1 | grep -a -v -E "Location|it/s\]|ep/s\]|%\|" | tail -22
