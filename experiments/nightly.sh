#!/bin/sh
# The nightly sweep, for cron: runs a grid into results/nightly/<date>, renders its report, and
# compares the night with the latest earlier one. Exits with `compare`'s code when it is not 0
# (6: a regression), else with `run`'s (0, or 3 when some runs failed); 2 for bad input.
#   30 22 * * * cd /srv/ctin-exp && mkdir -p results && experiments/nightly.sh >> results/nightly.log 2>&1 || echo "nightly failed: $?"
# Environment (defaults): CTIN_EXP (target/release/ctin-exp), NIGHTLY_GRID
# (experiments/nightly.yaml), NIGHTLY_RESULTS (results/nightly), NIGHTLY_REPORTS
# (reports/nightly), NIGHTLY_DATE (today, YYYY-MM-DD). Relative paths are from the repository's
# root. Other arguments go to `ctin-exp run` (not --results, --report or --detach: the script
# sets the first two, and a detached Slurm sweep would be compared before it ran).
set -u
cd "$(dirname "$0")/.." || exit 2
bin=${CTIN_EXP:-target/release/ctin-exp}
grid=${NIGHTLY_GRID:-experiments/nightly.yaml}
results=${NIGHTLY_RESULTS:-results/nightly}
reports=${NIGHTLY_REPORTS:-reports/nightly}
night=${NIGHTLY_DATE:-$(date +%F)}

if [ ! -x "$bin" ]; then
  echo "nightly: no ctin-exp binary at $bin (cargo build --release, or set CTIN_EXP)" >&2
  exit 2
fi
for argument in "$@"; do
  case $argument in
    --results | --results=* | --report | --report=* | --detach)
      echo "nightly: $argument is set by this script (see its header)" >&2
      exit 2
      ;;
  esac
done
case $night in
  [0-9][0-9][0-9][0-9]-[0-9][0-9]-[0-9][0-9]) ;;
  *)
    echo "nightly: NIGHTLY_DATE must be YYYY-MM-DD, got $night" >&2
    exit 2
    ;;
esac

"$bin" run "$grid" --results "$results/$night" --report "$reports/$night" "$@"
ran=$?
# 0: every run completed; 3: some failed or diverged (recorded, still compared); else stop.
case $ran in
  0 | 3) ;;
  *) exit $ran ;;
esac

# The latest earlier night with a plan (a night killed before it planned has none): folder names
# are dates, so they sort as text.
previous=""
for folder in $(ls -1 "$results" | grep -E '^[0-9]{4}-[0-9]{2}-[0-9]{2}$' | sort); do
  if expr "$folder" \< "$night" >/dev/null && [ -f "$results/$folder/plan.json" ]; then
    previous=$folder
  fi
done
if [ -z "$previous" ]; then
  echo "nightly: $night is the first night in $results; nothing to compare with"
  exit $ran
fi
"$bin" compare "$results/$previous" "$results/$night" --out "$reports/$night/compare"
compared=$?
if [ $compared -ne 0 ]; then
  exit $compared
fi
exit $ran
