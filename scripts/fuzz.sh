#!/usr/bin/env bash
# Runs every fuzz target (fuzz/fuzz_targets) for SECONDS each, one after the
# other, and prints each one's executions. New inputs go to
# fuzz/corpus-work/TARGET (not committed), seeded from fuzz/corpus/TARGET;
# a crash lands in fuzz/artifacts/TARGET and stops the script.
#
#   scripts/fuzz.sh [SECONDS] [TARGET...]      (default 600 s, all targets)
#
# Needs cargo-fuzz (`cargo install cargo-fuzz`); libFuzzer wants nightly
# flags, which RUSTC_BOOTSTRAP=1 allows on the stable toolchain.
set -euo pipefail
secs=${1:-600}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(session_file cdr_message datagram budgets alphapose cli_options import_csv ball_file results_file)
cd "$(dirname "$0")/../fuzz"
export RUSTC_BOOTSTRAP=1
mkdir -p logs
for t in "${targets[@]}"; do
  mkdir -p "corpus-work/$t"
  echo "== $t: ${secs}s"
  # rss_limit bounds memory (an unbounded allocation is a failure); timeout
  # flags any input that takes over 10 s (a hang).
  cargo fuzz run -O "$t" "corpus-work/$t" "corpus/$t" -- \
    -max_total_time="$secs" -rss_limit_mb=2048 -timeout=10 -print_final_stats=1 \
    >"logs/$t.log" 2>&1 || { echo "$t: FAILED, see fuzz/logs/$t.log and fuzz/artifacts/$t"; grep -E "ERROR|SUMMARY|panicked|out-of-memory|Slowest|in rig::|in ballrig" "logs/$t.log" | cut -c1-200 | head -20; exit 1; }
  grep -E "stat::number_of_executed_units|stat::peak_rss_mb" "logs/$t.log" | sed "s/^/$t: /"
done
