#!/usr/bin/env bash
# Merge the finished groups of a headline evaluation (eval.sh's OUT) into one report with coverage, and write
# OUT_DOCS/tables.md (the command, then the per-domain and per-task tables that `gato eval-merge` printed).
#   bash docs/results/headline/merge.sh EVAL_DIR OUT_DOCS "what was evaluated (one line)"
set -euo pipefail
EVAL=$1
DOCS=$2
WHAT=${3:-}
G=${G:-.venv/bin/gato}
order=(control-sokoban babyai metaworld mujoco dmc vl metaworld-rest-1 metaworld-rest-2 metaworld-rest-3 dmc-pixels
  babyai-b babyai-rest-1 babyai-rest-2 babyai-rest-3 babyai-rest-4 babyai-rest-5 atari)
groups=()
for g in "${order[@]}"; do [ -f "$EVAL/$g/eval_info.json" ] && groups+=("$g"); done
dirs=("${groups[@]/#/$EVAL/}")
list=$(IFS=,; echo "${groups[*]}")
out=$("$G" eval-merge "${dirs[@]}" --out "$DOCS" --markdown --coverage)
{
  echo "Printed by \`gato eval-merge $EVAL/{$list} --out $DOCS --markdown --coverage\`${WHAT:+ ($WHAT)}."
  echo
  # the two Markdown tables, each with a blank line after it
  awk '/^\| (domain|task) \|/{on=1} on && /^\|/{print; next} on{print ""; on=0}' <<<"$out" |
    awk 'BEGIN{prev=""} {if ($0=="" && prev=="") next; print; prev=$0}'
} >"$DOCS/tables.md"
grep -E '^coverage:|^all ' <<<"$out"
echo "wrote $DOCS/tables.md"
