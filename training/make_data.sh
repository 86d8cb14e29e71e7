#!/usr/bin/env bash
# Simulated sessions and their spin labels for training/train.py.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/ballrig
out=target/tcn
mkdir -p "$out"
for p in competitive novice heavy-spin; do
  for s in $(seq 101 132); do
    "$bin" simulate --shots 60 --seed "$s" --profile "$p" --players 3 --out "$out/train-$p-$s.mcap" >/dev/null
  done
  for s in 201 202; do
    "$bin" simulate --shots 60 --seed "$s" --profile "$p" --players 3 --out "$out/test-$p-$s.mcap" >/dev/null
  done
done
# Labelled two runs at a time (two cores). Seeds 101-116 were the first
# training set (train-a, train-b); 117-132 doubled it (train-c, train-d).
label() { "$bin" label "$@"; }
label "$out"/train-competitive-1{0[1-9],1[0-6]}.mcap "$out"/train-novice-10[1-9].mcap --out "$out/train-a" &
label "$out"/train-heavy-spin-1{0[1-9],1[0-6]}.mcap "$out"/train-novice-11[0-6].mcap --out "$out/train-b" &
wait
label "$out"/train-competitive-1{1[7-9],2[0-9],3[0-2]}.mcap "$out"/train-novice-1{1[7-9],2[0-4]}.mcap --out "$out/train-c" &
label "$out"/train-heavy-spin-1{1[7-9],2[0-9],3[0-2]}.mcap "$out"/train-novice-1{2[5-9],3[0-2]}.mcap --out "$out/train-d" &
wait
label "$out"/test-*.mcap --out "$out/test"
