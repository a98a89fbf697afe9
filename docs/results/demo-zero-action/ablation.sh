#!/usr/bin/env bash
# The copycat ablation on `make demo`'s data (README "The demo"): the demo's own training run again, with the
# same preset, data, seed, batches, step count and learning-rate schedule (read from the demo checkpoint's
# trainer_state.json), but with --zero-action-inputs, so no action token's value reaches the model's input
# (appendix G) and it cannot copy the action history. Then the demo's evaluation (same tasks, episodes, seed),
# and a per-task table of both checkpoints' normalized scores.
#   bash docs/results/demo-zero-action/ablation.sh [DEMO_DIR] [OUT]
set -euo pipefail
D=${1:-demo}
OUT=${2:-runs/demo-zero-action}
G=${G:-.venv/bin/gato}
PY=${PY:-.venv/bin/python}
HERE=$(dirname "$0")
ck=$D/run/$(cat "$D/run/latest")
read -r steps decay warmup < <($PY -c "import json,sys; s=json.load(open(sys.argv[1])); c=s['train_config']
print(s['step'], c['decay_steps'], c['warmup_steps'])" "$ck/trainer_state.json")
echo "== training $steps steps (decay $decay, warm-up $warmup) with --zero-action-inputs, as $ck was trained"
"$G" train --preset tiny --data "$D/data" --seed 0 --tokenizer "$D/data/tokenizer/tokenizer.model" --log-every 5 \
  --num-threads 2 --out "$OUT/run" --steps "$steps" --decay-steps "$decay" --warmup-steps "$warmup" \
  --save-every "$steps" --zero-action-inputs --resume
mapfile -t tasks < <($PY -c "import json,sys; print('\n'.join(json.load(open(sys.argv[1]))['tasks']))" "$D/eval/eval_info.json")
read -r episodes seed batch < <($PY -c "import json,sys; c=json.load(open(sys.argv[1]))['config']
print(c['episodes'], c['seed'], c['batch'])" "$D/eval/eval_info.json")
echo "== evaluating ${#tasks[@]} tasks x $episodes episodes, seed $seed"
"$G" eval --checkpoint "$OUT/run" --tasks "${tasks[@]}" --episodes "$episodes" --data "$D/data" --out "$OUT/eval" \
  --batch "$batch" --envs-per-worker 4 --seed "$seed"
$PY "$HERE/compare.py" "$D/eval/eval_info.json" "$OUT/eval/eval_info.json"
