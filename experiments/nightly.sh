#!/bin/sh
# The nightly sweep, for cron: runs a grid into results/nightly/<date>, renders its report, and
# compares the night with the latest earlier one. Exits with `compare`'s code (6: a regression),
# else with `run`'s (0, or 3 when some runs failed).
#   30 22 * * * cd /srv/ctin-exp && experiments/nightly.sh >> results/nightly.log 2>&1
# Environment (defaults): CTIN_EXP (target/release/ctin-exp), NIGHTLY_GRID
# (experiments/nightly.yaml), NIGHTLY_RESULTS (results/nightly), NIGHTLY_REPORTS
# (reports/nightly), NIGHTLY_DATE (today, YYYY-MM-DD). Arguments go to `ctin-exp run`.
set -u
bin=${CTIN_EXP:-target/release/ctin-exp}
grid=${NIGHTLY_GRID:-experiments/nightly.yaml}
results=${NIGHTLY_RESULTS:-results/nightly}
reports=${NIGHTLY_REPORTS:-reports/nightly}
night=${NIGHTLY_DATE:-$(date +%F)}

"$bin" run "$grid" --results "$results/$night" --report "$reports/$night" "$@"
ran=$?
# 0: every run completed; 3: some failed or diverged (recorded, still compared); else stop.
case $ran in
  0 | 3) ;;
  *) exit $ran ;;
esac

# The latest earlier night: folder names are dates, so they sort as text.
previous=$(ls -1 "$results" | grep -E '^[0-9]{4}-[0-9]{2}-[0-9]{2}$' | awk -v night="$night" '$0 < night' | sort | tail -n 1)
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
