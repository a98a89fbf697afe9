#!/usr/bin/env bash
# Merge the finished groups of a headline evaluation (eval.sh's OUT) into one report with coverage, and write
# OUT_DOCS/tables.md (the command, then the per-domain and per-task tables that `gato eval-merge` printed), and
# copy each group's episode journal, where it has one, to OUT_DOCS/episodes/GROUP.jsonl.
#   bash scripts/merge_evals.sh EVAL_DIR OUT_DOCS "what was evaluated (one line)"
set -euo pipefail
EVAL=$1
DOCS=$2
WHAT=${3:-}
G=${G:-.venv/bin/gato}
mapfile -t order < <(LIST_GROUPS=1 bash "$(dirname "$0")/eval.sh")  # eval.sh's groups, in its order
[ "${#order[@]}" -gt 0 ] || { echo "merge.sh: eval.sh listed no groups" >&2; exit 1; }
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
# per-episode records (length, termination, seed) of the groups that have a journal
for g in "${groups[@]}"; do
  if [ -f "$EVAL/$g/episodes.jsonl" ]; then mkdir -p "$DOCS/episodes" && cp "$EVAL/$g/episodes.jsonl" "$DOCS/episodes/$g.jsonl"; fi
done
grep -E '^coverage:|^all ' <<<"$out"
echo "wrote $DOCS/tables.md"
