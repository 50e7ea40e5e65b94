#!/usr/bin/env bash
# Regenerates results/baselines.md: the random, random-walk and oracle
# baselines on the test split of both scene sets, 1 and 2 agents,
# 500 episodes, seed 0, heard sounds.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q -p mastavn
bin=target/release/mastavn
{
  echo "# Baselines (test split, heard sounds, 500 episodes, seed 0)"
  echo
  echo "Regenerate with \`bash results/baselines.sh\`. Each row is printed by"
  echo "\`mastavn eval --policy P --set S --split test --sounds heard --agents N --episodes 500 --seed 0\`."
  echo "Intervals are 95% (normal approximation); DTG is the distance to goal at the end."
  echo
  echo '```'
  $bin eval --policy oracle --episodes 1 | head -1
  for set in replica-like mp3d-like; do
    for p in random random-walk oracle; do
      for n in 1 2; do
        $bin eval --policy "$p" --set "$set" --split test --sounds heard --agents "$n" --episodes 500 --seed 0 | tail -1
      done
    done
  done
  echo '```'
} > results/baselines.md
cat results/baselines.md
