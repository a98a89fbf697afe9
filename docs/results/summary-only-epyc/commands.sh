#!/bin/bash
# The demo's recipe on make demo's data for a fixed number of steps, with EXTRA added to gato train (here
# --summary-only), then the demo's evaluation (DEMO_CONTEXT, 10 episodes a task on the evaluation seeds), or with
# EVAL_EXTRA in place of DEMO_CONTEXT into EVAL_DIR. Run from the repository root after make demo.
#   W=runs/so1 STEPS=6700 EXTRA="--summary-only" bash THIS
#   W=runs/so1 TRAIN=0 EVAL_DIR=runs/so1/eval-paper EVAL_EXTRA="--prompt-tokens 0" bash THIS   # whole history
# 6,700 steps of --summary-only take the wall-clock of the demo's 11,425 plain steps on the same CPU (0.19 against
# 0.11 s a step, measured alternately); a step count keeps a run comparable while other work shares the CPU.
set -e
D=${D:-demo/data}
W=${W:?set W to the run directory}
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
CTX=${EVAL_EXTRA:-$(.venv/bin/python -c "from gato.demo.pipeline import DEMO_CONTEXT; print(' '.join(DEMO_CONTEXT))")}
if [ "${TRAIN:-1}" = 1 ] && [ ! -f $W/model.safetensors ]; then
  STEPS=${STEPS:?set STEPS}
  .venv/bin/gato train --preset tiny --data $D --seed ${SEED:-0} --tokenizer $D/tokenizer/tokenizer.model --log-every 5 \
    --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --domain-weights text=0.5 vision=0.5 \
    --zero-action-inputs --early-windows 0.5 --out $W --steps $STEPS --schedule steps --save-every 200 --keep-last 3 \
    --resume --no-progress $EXTRA 2>&1 | grep -a -v -E "WARNING: Location|it/s\]|ep/s\]|%\|" | tail -3
fi
.venv/bin/gato eval --checkpoint $W --tasks $TASKS --episodes ${EPISODES:-10} --data $D --out ${EVAL_DIR:-$W/eval} \
  --batch 32 --envs-per-worker 4 --seed 2000000000 --precision auto $CTX 2>&1 \
  | grep -a -v -E "Location|it/s\]|ep/s\]|%\|" | tail -22
