#!/usr/bin/env bash
# The VIMA-style table at the paper's level (issue 21): both action heads, seeds per row, two
# processes side by side on one thread each, every run resumable (a row finished before with
# the same settings is read back; a trained row is only evaluated again). Run folders live in
# $ISTAR_RUNS/vima (default /var/tmp/istar-runs/vima), outside the clone.
#
#   bash scripts/vima.sh validate [HEAD...]   every row on the validation episodes (master seed
#                                             500,000): where the table's choices are made
#   bash scripts/vima.sh test [HEAD...]       the same trained rows on the test episodes (master
#                                             seed 1,000,000), once, after every choice
#   bash scripts/vima.sh report               docs/results/vima-seeds.md + .json from the test
#                                             tables there are (scripts/vima_seeds.py)
#
# HEAD is bins (VIMA's absolute bins, Gaussian-smoothed targets) or pointer (default: both).
# VIMA-Small, VIMA-Large and iSTAR get training seeds 0 1 2, the other rows seed 0; one process
# per head and seed, two at a time. The
# recipe: $VIMA_DEMOS oracle demonstrations per training task (default 2500, from training
# seed 0), $VIMA_STEPS steps (default 10000), $VIMA_EVAL episodes per task and level (default
# 20), weight decay 1e-4, the pad target on the subprompt's tail. ISTAR_BIN as scripts/runs.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
# RUNS, ISTAR and two_lanes (scripts/runs.sh); a debug build is refused by the table's own
# warning and its JSON's `build`, and the default here is the release build.
source scripts/runs.sh
DEMOS="${VIMA_DEMOS:-2500}"
STEPS="${VIMA_STEPS:-10000}"
EVAL="${VIMA_EVAL:-20}"
SEEDED=(vima-small vima-large istar)
ONCE=(stacked no-graph no-align no-entropy istar-encdec)

# table HEAD SEED EVAL_SEED ROWS: rows (comma-separated) of one head and training seed, one
# process (its oracle demonstrations collected once for its rows), into $RUNS/vima/HEAD/sSEED
# (a folder per row); its report is e<EVAL_SEED>-<first row>.md + .json there.
table() {
  local head=$1 seed=$2 eval_seed=$3 rows=$4 out="$RUNS/vima/$1/s$2"
  local sigma=0 name="e$3-${4%%,*}"
  [ "$head" = bins ] && sigma=1
  mkdir -p "$out"
  RAYON_NUM_THREADS=1 "$ISTAR" vima table --head "$head" --rows "$rows" --demos "$DEMOS" --steps "$STEPS" \
    --eval-episodes "$EVAL" --bin-sigma "$sigma" --weight-decay 1e-4 --w-pad 1 --seed 0 --train-seed "$seed" \
    --eval-seed "$eval_seed" --threads 1 --out "$out" --report "$out/$name" --json > /dev/null 2> "$out/$name.log"
  echo "table: $head seed $seed: $rows (evaluation seed $eval_seed)" >&2
}

rows_of() { # rows_of EVAL_SEED HEAD...: per head, seed 0's every row, then seeds 1 and 2's seeded rows
  local eval_seed=$1 jobs=() h s all seeded
  shift
  all="$(IFS=,; echo "${SEEDED[*]},${ONCE[*]}")"
  seeded="$(IFS=,; echo "${SEEDED[*]}")"
  for h in "$@"; do jobs+=("table $h 0 $eval_seed $all"); done
  for s in 1 2; do for h in "$@"; do jobs+=("table $h $s $eval_seed $seeded"); done; done
  two_lanes "${jobs[@]}"
}

heads() { [ $# -gt 0 ] && echo "$@" || echo bins pointer; }

case "${1:-}" in
  validate)
    shift
    # shellcheck disable=SC2046
    rows_of 500000 $(heads "$@")
    ;;
  test)
    shift
    # shellcheck disable=SC2046
    rows_of 1000000 $(heads "$@")
    python3 scripts/vima_seeds.py --runs "$RUNS/vima" --eval-seed 1000000 --out docs/results/vima-seeds
    ;;
  report)
    python3 scripts/vima_seeds.py --runs "$RUNS/vima" --eval-seed 1000000 --out docs/results/vima-seeds
    ;;
  *)
    sed -n '2,/^set -euo/p' "$0" | grep '^#' >&2
    exit 2
    ;;
esac
