#!/usr/bin/env bash
# Regenerates the results tables from the shipped checkpoints: every row is
# `mastavn eval … --json` on the test split of its scene set (500 episodes,
# seed 0, heard and unheard sounds), its JSON kept in results/eval/, the table
# printed as Markdown.
#   results/tables.sh                      # every row
#   results/tables.sh mast-mp3d oracle-2   # only the rows named
#   EPISODES=100 results/tables.sh
set -euo pipefail
cd "$(dirname "$0")/.."
EPISODES=${EPISODES:-500}
BIN=${MASTAVN:-target/release/mastavn}
[ -x "$BIN" ] || cargo build --release -p mastavn
mkdir -p results/eval

C=results/checkpoints
# name | scene set | policy | agents | how it was trained
ROWS=(
  "random-walk-1|replica-like|random-walk|1|—"
  "random-walk-2|replica-like|random-walk|2|—"
  "avnav1-replica|replica-like|$C/avnav1-replica.safetensors|1|AV-Nav, DAgger, 1.0M env steps (results/runs/avnav1-dagger-replica)"
  "avnav-replica|replica-like|$C/avnav-replica.safetensors|2|AV-Nav, DAgger, 1.0M env steps (results/runs/avnav-dagger-replica)"
  "mast-replica-dagger|replica-like|$C/mast-replica-dagger.safetensors|2|DAgger, 1.0M env steps (results/runs/mast-dagger-replica)"
  "mast-replica|replica-like|$C/mast-replica.safetensors|2|DAgger 1.0M, then PPO 300k env steps (results/runs/mast-dagger-ppo-replica)"
  "mast-ppo-replica|replica-like|$C/mast-ppo-replica.safetensors|2|PPO from scratch, 2.17M env steps (results/runs/ppo-scratch/e-constant-lr)"
  "mast-no-encoder-replica|replica-like|$C/mast-no-encoder-replica.safetensors|2|w/o EN, DAgger, 1.0M env steps (results/runs/mast-no-encoder-dagger-replica)"
  "mast-no-decoder-replica|replica-like|$C/mast-no-decoder-replica.safetensors|2|w/o DE, DAgger, 1.0M env steps (results/runs/mast-no-decoder-dagger-replica)"
  "oracle-2|replica-like|oracle|2|— (privileged: the map and the target)"
  "random-walk-1-mp3d|mp3d-like|random-walk|1|—"
  "random-walk-2-mp3d|mp3d-like|random-walk|2|—"
  "mast-mp3d|mp3d-like|$C/mast-mp3d.safetensors|2|DAgger, 1.0M env steps (results/runs/mast-dagger-mp3d)"
  "avnav-mp3d|mp3d-like|$C/avnav-mp3d.safetensors|2|AV-Nav, DAgger, 1.0M env steps (results/runs/avnav-dagger-mp3d)"
  "oracle-2-mp3d|mp3d-like|oracle|2|— (privileged: the map and the target)"
)

echo "| policy | set | agents | trained by | heard SR | heard SPL | heard SNA | unheard SR | unheard SPL | unheard SNA |"
echo "|---|---|---|---|---|---|---|---|---|---|"
for row in "${ROWS[@]}"; do
  IFS='|' read -r name set policy agents how <<<"$row"
  if [ $# -gt 0 ] && [[ ! " $* " == *" $name "* ]]; then
    continue
  fi
  cells=""
  for sounds in heard unheard; do
    out="results/eval/${name}-test-${sounds}.json"
    "$BIN" eval --policy "$policy" --set "$set" --split test --sounds "$sounds" \
      --agents "$agents" --episodes "$EPISODES" --seed 0 --json >"$out"
    cells+=$(jq -r '"| \(.sr*10|round/10) ± \(.sr_ci95*10|round/10) | \(.spl*10|round/10) ± \(.spl_ci95*10|round/10) | \(.sna*10|round/10) ± \(.sna_ci95*10|round/10) "' "$out")
  done
  echo "| $name | $set | $agents | $how ${cells}|"
done
