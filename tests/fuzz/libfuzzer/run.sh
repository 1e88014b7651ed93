#!/bin/sh
# Coverage-guided fuzzing of every libFuzzer target, SECONDS each (default 300), from the seed
# corpus the in-process driver keeps. Installs cargo-fuzz if missing; needs the nightly toolchain
# (`rustup toolchain list` shows it on this workplace's machines). The first build instruments
# burn and polars: about 20 minutes on 2 cores. Findings land in tests/fuzz/libfuzzer/artifacts/;
# each target's last libFuzzer status line goes to target/fuzz-stats/libfuzzer-<target>.txt, and
# all of them to target/fuzz-stats/libfuzzer.txt.
#
#   sh tests/fuzz/libfuzzer/run.sh [SECONDS] [TARGET...]
set -eu
cd "$(dirname "$0")/../../.."
seconds="${1:-300}"
[ "$#" -gt 0 ] && shift
targets="${*:-grid overrides ronin_hdf5 ronin_info_json asl_imu_csv ridi_csv oxiod_imu_csv idol_feather checkpoint_contents dataset_cache result_json}"
fuzz_dir=tests/fuzz/libfuzzer

command -v cargo-fuzz >/dev/null 2>&1 || cargo install cargo-fuzz --locked
# Seeds: the inputs the in-process driver keeps in 2 s per target.
CTIN_EXP_FUZZ_SECONDS=2 CTIN_EXP_FUZZ_CORPUS_OUT="$PWD/$fuzz_dir/corpus" cargo test -q -- fuzz:: >/dev/null
# No AddressSanitizer: the code is safe Rust (unsafe_code = forbid); the sanitizer would only
# slow the instrumented burn and polars down.
cargo +nightly fuzz build --fuzz-dir "$fuzz_dir" -O -s none
mkdir -p target/fuzz-stats
status=0
for target in $targets; do
  mkdir -p "$fuzz_dir/corpus/$target"
  log="target/fuzz-stats/libfuzzer-$target.log"
  if cargo +nightly fuzz run --fuzz-dir "$fuzz_dir" -O -s none "$target" "$fuzz_dir/corpus/$target" -- \
      -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 >"$log" 2>&1; then
    verdict=ok
  else
    verdict="FINDING (see $log)"
    status=1
  fi
  runs=$(grep -E '^stat::number_of_executed_units' "$log" | awk '{print $2}')
  done_line=$(grep -E '#[0-9]+[[:space:]]+DONE' "$log" | tail -n 1)
  echo "$target: $verdict; ${seconds} s; executions ${runs:-?}; ${done_line:-no DONE line}" |
    tee "target/fuzz-stats/libfuzzer-$target.txt"
done
# One summary line per target, from this run or an earlier one.
cat target/fuzz-stats/libfuzzer-*.txt > target/fuzz-stats/libfuzzer.txt
exit "$status"
