#!/usr/bin/env bash
# A second spread of BabyAI levels for the headline evaluation (line 3 of eval_subset.txt: every 16th level from
# the 9th), run after eval.sh when time allows, then one merged report over every finished group.
#   bash docs/results/headline/eval_extra.sh [CHECKPOINT_OR_RUN] [OUT]
set -u
C=${1:-runs/headline-small}
OUT=${2:-runs/headline-eval}
G=${G:-.venv/bin/gato}
SUBSET=$(dirname "$0")/eval_subset.txt
echo "== babyai-b $(date -u +%T)"
"$G" eval --checkpoint "$C" --data data/all --episodes 20 --batch 32 --envs-per-worker 4 --seed 100000 \
  --out "$OUT/babyai-b" --tasks $(sed -n 3p "$SUBSET")
done_dirs=()
for d in "$OUT"/*/; do [ -f "$d/eval_info.json" ] && [ "$(basename "$d")" != all ] && done_dirs+=("$d"); done
"$G" eval-merge "${done_dirs[@]}" --out "$OUT/all" --markdown
