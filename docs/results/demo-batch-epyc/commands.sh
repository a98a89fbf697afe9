#!/bin/bash
# The demo's training and evaluation on make demo's data, with one setting changed (EXTRA, e.g. "--batch-size 4").
# Run from the repository root after make demo: D is its data, W the run directory, M the demo's training minutes.
# The training is the demo's before it added --early-windows 0.5 (pass that in EXTRA for the current recipe).
# EVAL_EXTRA adds gato eval flags (e.g. "--prompt-tokens 0"), EVAL_DIR is its output (default W/eval) and
# EPISODES its episodes per task (default 10, the demo's); TRAIN=0 evaluates W's checkpoint without training.
set -e
D=${D:-demo/data}
W=${W:?set W to the run directory}
EXTRA=${EXTRA:-}
EVAL_EXTRA=${EVAL_EXTRA:-}
EVAL_DIR=${EVAL_DIR:-$W/eval}
EPISODES=${EPISODES:-10}
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
if [ "${TRAIN:-1}" = 1 ] && [ ! -f $W/model.safetensors ] && [ ! -d $EVAL_DIR ]; then
  M=${M:?set M to the demo training minutes (report.md)}
  .venv/bin/gato train --preset tiny --data $D --seed 0 --tokenizer $D/tokenizer/tokenizer.model --log-every 5 \
    --num-threads 2 --precision auto --seq-len 512 --domain-weights text=0.5 vision=0.5 --zero-action-inputs \
    --out $W --steps 10000000 --schedule time --max-minutes $M --save-every 100 --keep-last 10 --resume --no-progress $EXTRA \
    2>&1 | grep -v Location | tail -3
fi
.venv/bin/gato eval --checkpoint $W --tasks $TASKS --episodes $EPISODES --data $D --out $EVAL_DIR --batch 32 \
  --envs-per-worker 4 --seed 2000000000 --precision auto $EVAL_EXTRA 2>&1 | grep -v -E "Location|it/s\]|ep/s\]|%\|" | tail -30
