#!/usr/bin/env bash
# Headline evaluation (README "Headline run"): 20 prompted episodes per task, one `gato eval` per domain group
# (rows of one group have similar step lengths, so batches waste little padding), most important first, then
# one merged report over the groups that finished. A group whose eval_info.json exists is skipped, and a
# group that was stopped resumes from its episode journal (OUT/GROUP/episodes.jsonl), so nothing finished is lost. BabyAI and Meta-World use the fixed spreads in eval_subset.txt
# (line 1: every 16th BabyAI level in sorted order; line 2: every 10th Meta-World task; line 3: every 16th
# BabyAI level from the 9th) first, so that an early stop still covers every domain; lines 9-11 hold the other
# 45 Meta-World tasks and lines 4-8 the other 80 BabyAI levels (about 3.5 CPU hours; BabyAI has the paper's
# numbers to compare with, so it goes before Atari). Atari comes last, capped at 2,500 env steps per episode
# (`--max-steps`; a policy that never serves the ball would otherwise play each episode to the 27,000-step
# cap). A capped task's random and expert returns are measured under the same cap (10 episodes each), not
# read from its card. All of it takes several CPU hours; a stopped group resumes.
#   bash scripts/eval_all_tasks.sh [CHECKPOINT_OR_RUN] [OUT]
#   LIST_GROUPS=1 bash scripts/eval_all_tasks.sh    # print the group names in order, run nothing
set -u
C=${1:-runs/headline-small}
OUT=${2:-runs/headline-eval}
G=${G:-.venv/bin/gato}
SUBSET=$(dirname "$0")/eval_subset.txt
common=(--checkpoint "$C" --data data/all --episodes 20 --batch 32 --envs-per-worker 4 --seed 100000)
run() {
  local name=$1; shift
  if [ -n "${LIST_GROUPS:-}" ]; then echo "$name"; return; fi  # merge.sh reads the group order from here
  if [ -f "$OUT/$name/eval_info.json" ]; then echo "== $name: done already"; return; fi
  echo "== $name $(date -u +%T)"
  "$G" eval "${common[@]}" --out "$OUT/$name" --tasks "$@"
}
merge() {
  local dirs=()
  for d in "$OUT"/*/; do [ -f "$d/eval_info.json" ] && [ "$(basename "$d")" != all ] && dirs+=("$d"); done
  "$G" eval-merge "${dirs[@]}" --out "$OUT/all" --markdown
}
trap 'echo "== interrupted: merging the finished groups"; merge; exit 130' INT TERM
run control-sokoban 'control/*' 'sokoban/*'
run babyai $(sed -n 1p "$SUBSET")
run metaworld $(sed -n 2p "$SUBSET")
run mujoco 'mujoco/*'
run dmc 'dmc/*'
run vl 'text/*' 'vision/*'
for i in 1 2 3; do run "metaworld-rest-$i" $(sed -n "$((i + 8))p" "$SUBSET"); done
run dmc-pixels 'dmc-pixels/*'
run babyai-b $(sed -n 3p "$SUBSET")
for i in 1 2 3 4 5; do run "babyai-rest-$i" $(sed -n "$((i + 3))p" "$SUBSET"); done
run atari 'atari/*' --max-steps 2500 --reference-episodes 10
[ -n "${LIST_GROUPS:-}" ] || merge
