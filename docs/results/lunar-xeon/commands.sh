#!/bin/bash
# LunarLander alone (512- and 256-token windows) and beside the other two control tasks, on make demo's data (aa9a63e's fresh clone)
set -e
# run from the repository root after make demo: D is its data, W where the runs go
D=${D:-demo/data}
W=${W:-runs/lunar}
mkdir -p $W
common="--preset tiny --tokenizer $D/tokenizer/tokenizer.model --zero-action-inputs --seq-len 512 --schedule time --steps 10000000 --save-every 100000 --num-threads 2 --no-progress --log-every 25"
ev() { .venv/bin/gato eval --checkpoint $1 --tasks control/LunarLander-v3 --episodes 20 --data $D --out $1/eval --batch 20 --envs-per-worker 4 --seed 2000000000 --precision auto 2>&1 | grep -v Location | tail -3; }
if [ ! -d $W/alone ]; then .venv/bin/gato train $common --data $D/control__LunarLander-v3 --out $W/alone --max-minutes 1.5 2>&1 | grep -v Location | tail -2; fi
ev $W/alone
if [ ! -d $W/control3 ]; then .venv/bin/gato train $common --data $D/control__LunarLander-v3 $D/control__CartPole-v1 $D/control__MountainCar-v0 --out $W/control3 --max-minutes 4.5 2>&1 | grep -v Location | tail -2; fi
ev $W/control3
if [ ! -d $W/alone256 ]; then .venv/bin/gato train ${common/--seq-len 512/--seq-len 256} --data $D/control__LunarLander-v3 --out $W/alone256 --max-minutes 1.5 2>&1 | grep -v Location | tail -2; fi
ev $W/alone256
