#!/usr/bin/env bash
# Simulated sessions and their spin labels for training/train.py.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/ballrig
out=target/tcn
mkdir -p "$out"
for p in competitive novice heavy-spin; do
  for s in $(seq 101 116); do
    "$bin" simulate --shots 60 --seed "$s" --profile "$p" --players 3 --out "$out/train-$p-$s.mcap" >/dev/null
  done
  for s in 201 202; do
    "$bin" simulate --shots 60 --seed "$s" --profile "$p" --players 3 --out "$out/test-$p-$s.mcap" >/dev/null
  done
done
# Two label runs side by side (two cores).
"$bin" label "$out"/train-competitive-*.mcap "$out"/train-novice-10[1-9].mcap --out "$out/train-a" &
"$bin" label "$out"/train-heavy-spin-*.mcap "$out"/train-novice-11[0-6].mcap --out "$out/train-b" &
wait
"$bin" label "$out"/test-*.mcap --out "$out/test"
