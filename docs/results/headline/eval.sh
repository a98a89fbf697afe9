#!/usr/bin/env bash
# Headline evaluation (README "Headline run"): 20 prompted episodes per task, one `gato eval` per domain group
# (rows of one group have similar step lengths, so batches waste little padding), most important first, then
# one merged report. BabyAI and Meta-World use the fixed spread of tasks in eval_subset.txt (every 16th BabyAI
# level and every 10th Meta-World task in sorted order; eval_extra.sh adds line 3, a second BabyAI spread): all
# 92 + 50 at 20 episodes do not fit a CPU session.
# Atari is left out: a policy that never serves runs each episode to the 27,000-step cap.
#   bash docs/results/headline/eval.sh [CHECKPOINT_OR_RUN] [OUT]
set -u
C=${1:-runs/headline-small}
OUT=${2:-runs/headline-eval}
G=${G:-.venv/bin/gato}
SUBSET=$(dirname "$0")/eval_subset.txt
common=(--checkpoint "$C" --data data/all --episodes 20 --batch 32 --envs-per-worker 4 --seed 100000)
run() { local name=$1; shift; echo "== $name $(date -u +%T)"; "$G" eval "${common[@]}" --out "$OUT/$name" --tasks "$@"; }
run control-sokoban 'control/*' 'sokoban/*'
run vl 'text/*' 'vision/*'
run babyai $(sed -n 1p "$SUBSET")
run metaworld $(sed -n 2p "$SUBSET")
run mujoco-dmc 'mujoco/*' 'dmc/*'
run dmc-pixels 'dmc-pixels/*'
done_dirs=()
for d in "$OUT"/*/; do [ -f "$d/eval_info.json" ] && [ "$(basename "$d")" != all ] && done_dirs+=("$d"); done
"$G" eval-merge "${done_dirs[@]}" --out "$OUT/all" --markdown
