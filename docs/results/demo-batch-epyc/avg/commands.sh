#!/bin/bash
# The mean of a demo run's last ten checkpoints, evaluated like the demo (the same tasks, episodes and seeds).
# STEPS: the checkpoints averaged; the run of 2afbdfc used "3800 3900 4000 4100 4200 4300 4400 4500 4600 4710",
# the run of f28845a "3100 3200 3300 3400 3500 3600 3700 3800 3900 4016".
set -e
STEPS=${STEPS:?set STEPS to the checkpoint steps to average}
CK=$(for s in $STEPS; do echo demo/run/checkpoint-$s; done)
python docs/results/demo-batch-epyc/avg/average.py runs/avg10 $CK
W=runs/avg10 TRAIN=0 EVAL_DIR=runs/avg10/eval bash docs/results/demo-batch-epyc/commands.sh
