#!/bin/bash
# Ten times the control and Sokoban episodes (400 per task) on a copy of make demo's data, then the demo's training
# on its clock (M: the demo's training minutes, report.md) and its evaluation against the original data's cards.
set -e
M=${M:?set M to the demo training minutes (report.md)}
cp -r demo/data runs/more-data
.venv/bin/gato collect control/CartPole-v1 control/MountainCar-v0 control/LunarLander-v3 sokoban/Sokoban-6x6-1box \
  sokoban/Sokoban-7x7-2box --episodes 400 --out runs/more-data --workers 2 --random-episodes 20 --seed 0 --no-progress
.venv/bin/gato train --preset tiny --data runs/more-data --seed 0 --tokenizer runs/more-data/tokenizer/tokenizer.model \
  --log-every 5 --num-threads 2 --precision auto --seq-len 512 --batch-size 4 --domain-weights text=0.5 vision=0.5 \
  --zero-action-inputs --out runs/more --steps 10000000 --schedule time --max-minutes $M --save-every 100 --resume \
  --no-progress
TASKS=$(.venv/bin/python -c "from gato.demo.pipeline import DEFAULT_TASKS; print(' '.join(DEFAULT_TASKS))")
.venv/bin/gato eval --checkpoint runs/more --tasks $TASKS --episodes 10 --data demo/data --out runs/more/eval --batch 32 \
  --envs-per-worker 4 --seed 2000000000 --precision auto
