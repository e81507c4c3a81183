#!/usr/bin/env bash
# Where structure should matter (docs/results/structure.md + .json, scripts/structure.py): one
# command per section. Run folders live outside the clone, in $ISTAR_RUNS (default
# /var/tmp/istar-runs), so that a later session on the same machine continues them; every run
# checkpoints and resumes. Each finished run is played once on the test seeds (from 1,000,000)
# into a record of its own in docs/results/structure-runs/ (committed), and the report is
# rebuilt from every record there.
#
#   bash scripts/structure.sh horizon [SEED...]   Proposition 1: `goal`, `subs` and iSTAR trained
#                                                 by `istar train`'s recipe on horizon-1..4
#                                                 (default seeds 0 1 2, two runs side by side,
#                                                 one thread each), each finished run evaluated
#                                                 on horizon-1..6 (50 test seeds per T), then
#                                                 the report
#   bash scripts/structure.sh horizon-train [SEED...]
#                                                 the training alone
#   bash scripts/structure.sh label-noise         the label-noise curve: iSTAR trained by the recipe
#                                                 on the full suite with a noisy annotator (5
#                                                 votes, majority, flags): 20% on seeds 0 1 2, 5%
#                                                 and 10% on seed 0, and 20% with the flagged
#                                                 segments labelled again (--refine-flagged) on
#                                                 seed 0; 0% is the table's iSTAR runs
#                                                 (docs/results/realworld-runs/istar-s*.json, the
#                                                 same recipe and code); each run recorded on the
#                                                 test seeds (50 per variant), then the report
#   bash scripts/structure.sh relational [SEED...]
#                                                 the low-information regime: `goal`, `subs` and
#                                                 iSTAR trained by the recipe on the relational
#                                                 family's every-colour and not-shape (default
#                                                 seeds 0 1 2), each finished run evaluated on
#                                                 those and their held-out twins (50 test seeds
#                                                 each), then the report
#   bash scripts/structure.sh relational-train [SEED...]
#                                                 the training alone
#   bash scripts/structure.sh report              the report from the records there are
#
# ISTAR_BIN runs a binary built before (a copy, so that rebuilding the clone mid-experiment does
# not change the runs still to start); by default the clone's release build (scripts/runs.sh).
set -euo pipefail
cd "$(dirname "$0")/.."
# RUNS, ISTAR, run and two_lanes (scripts/runs.sh).
source scripts/runs.sh
REC=docs/results/structure-runs
TRAIN_T=horizon-1,horizon-2,horizon-3,horizon-4
EVAL_T=horizon-1,horizon-2,horizon-3,horizon-4,horizon-5,horizon-6

horizon_train() {
  local seeds=("${@:-0 1 2}") jobs=()
  for s in ${seeds[*]}; do for m in istar goal subs; do jobs+=("run '$RUNS/horizon' $m $s --variants $TRAIN_T"); done; done
  two_lanes "${jobs[@]}"
}

# record FAMILY VARIANTS: each finished run of $RUNS/FAMILY, once, on the test seeds of
# VARIANTS (50 each) into $REC/FAMILY-METHOD-sSEED.json. A retrained run's record must be
# deleted by hand before it is played again.
record() {
  local family=$1 variants=$2
  mkdir -p "$REC"
  for f in "$RUNS/$family"/*-small-s*/model.istar; do
    [ -f "$f" ] || continue
    local d="${f%/model.istar}" name
    name="$(basename "$d")"
    local method="${name%%-small-s*}" seed="${name##*-s}"
    local out="$REC/$family-$method-s$seed"
    [ -f "$out.json" ] && continue
    "$ISTAR" eval --weights "$method=$f" --variant "$variants" --episodes 50 --threads "${ISTAR_THREADS:-2}" \
      --report "$out" --command "bash scripts/structure.sh $family" --json > /dev/null
    rm -f "$out.md"
    echo "recorded: $out.json" >&2
  done
}

horizon_record() { record horizon "$EVAL_T"; }

# The relational family: trained on every-colour and not-shape, evaluated on their held-out
# twins too (colour x shape pairs the training scenes never show; sim::tasks::HELD_OUT_PAIRS).
REL_TRAIN=every-colour,not-shape
REL_EVAL=every-colour,not-shape,every-colour-held-out,not-shape-held-out

relational_train() {
  local seeds=("${@:-0 1 2}") jobs=()
  for s in ${seeds[*]}; do for m in istar goal subs; do jobs+=("run '$RUNS/relational' $m $s --variants $REL_TRAIN"); done; done
  two_lanes "${jobs[@]}"
}

relational_record() { record relational "$REL_EVAL"; }

# The label-noise runs: "LEVEL[:refined] SEED" each.
NOISE_RUNS=("0.2 0" "0.2 1" "0.2 2" "0.05 0" "0.1 0" "0.2:refined 0")

noise_dir() { # noise_dir LEVEL[:refined]: the run folder of a level
  local level="${1%%:*}" refined=""
  [ "$1" != "$level" ] && refined=-refined
  echo "$RUNS/label-noise/noise$level$refined"
}

noise_run() { # noise_run LEVEL[:refined] SEED
  local spec=$1 seed=$2 level="${1%%:*}" flags=()
  [ "$spec" != "$level" ] && flags=(--refine-flagged)
  run "$(noise_dir "$spec")" istar "$seed" --label-noise "$level" --votes 5 "${flags[@]}"
}

noise_train() {
  local jobs=()
  for r in "${NOISE_RUNS[@]}"; do jobs+=("noise_run $r"); done
  two_lanes "${jobs[@]}"
}

# Each finished label-noise run, once, on the suite's test seeds, with its labelling report.
noise_record() {
  mkdir -p "$REC"
  for r in "${NOISE_RUNS[@]}"; do
    local spec="${r% *}" seed="${r#* }" out
    out="$(noise_dir "$spec")"
    local f="$out/istar-small-s$seed/model.istar" name
    name="label-noise-$(basename "$out" | sed 's/^noise//')-s$seed"
    [ -f "$f" ] || continue
    [ -f "$REC/$name.json" ] && continue
    "$ISTAR" eval --weights "istar=$f" --episodes 50 --threads "${ISTAR_THREADS:-2}" \
      --report "$REC/$name" --command "bash scripts/structure.sh label-noise" --json > /dev/null
    rm -f "$REC/$name.md"
    cp "$out"/labels-noise*-s"$seed".json "$REC/$name-labels.json"
    echo "recorded: $REC/$name.json" >&2
  done
}

report() {
  mkdir -p "$REC"
  python3 scripts/structure.py --runs "$REC" --out docs/results/structure
}

case "${1:-}" in
  horizon)
    shift
    horizon_train "$@"
    horizon_record
    report
    ;;
  horizon-train)
    shift
    horizon_train "$@"
    ;;
  relational)
    shift
    relational_train "$@"
    relational_record
    report
    ;;
  relational-train)
    shift
    relational_train "$@"
    ;;
  label-noise)
    noise_train
    noise_record
    report
    ;;
  report)
    horizon_record
    relational_record
    noise_record
    report
    ;;
  *)
    sed -n '2,/^set -euo/p' "$0" | grep '^#' >&2
    exit 2
    ;;
esac
