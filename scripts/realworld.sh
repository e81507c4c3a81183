#!/usr/bin/env bash
# The real-world experiment (docs/results/realworld.md): iSTAR, goal-only and goal + subtasks
# trained by `istar train`'s default recipe on the ten-variant suite, and the recipe's ablation on
# `goal`. Run folders live outside the clone, in $ISTAR_RUNS (default /var/tmp/istar-runs), so a
# later session on the same machine continues them; every run checkpoints and resumes. The
# table's runs are in $ISTAR_RUNS/table. The runs of the recipe before 2026-12-24 (`--phases 5`,
# docs/results/realworld-phases5.md) are $ISTAR_RUNS/*-small-s*; the experiments that were
# measured on that recipe (rotscale to memory-full below) pass `--phases 5` so that they still
# train what they measured.
#
#   bash scripts/realworld.sh train [SEED...]   train what is missing (default seeds 0 1 2), two
#                                               runs side by side, one thread each
#   bash scripts/realworld.sh train-phases5 [SEED...]
#                                               the same with the earlier recipe (--phases 5) into
#                                               $ISTAR_RUNS, the runs the experiments below compare
#   bash scripts/realworld.sh ablation          the recipe ablation of `goal` (seed 0)
#   bash scripts/realworld.sh report            evaluate every finished run not yet recorded on the
#                                               test seeds (from 1,000,000; 50 per variant), into
#                                               docs/results/realworld-runs/, and write the report
#                                               from every record there (and the earlier recipe's
#                                               from docs/results/realworld-runs/phases5/)
#   bash scripts/realworld.sh validate          evaluate every finished run on validation seeds
#                                               (from 500,000; 10 per variant), where choices are made
#   bash scripts/realworld.sh ship [METHOD...]  the seed-0 runs of these methods (default istar goal
#                                               subs) into weights/ (training what is missing
#                                               first), in int8 (docs/results/int8-paired.md,
#                                               int8-pooled.md)
#   bash scripts/realworld.sh ship-phases5 [METHOD...]
#                                               the same from the earlier recipe's runs
#   bash scripts/realworld.sh ship-check        which files to ship: the recipe's seed-0 runs in half
#                                               precision and in int8; validation seeds (10 per
#                                               variant, the seeds of the shipped files' earlier
#                                               figures in docs/results/int8-validation-f16.md)
#   bash scripts/realworld.sh int8              does int8 cost the shipped files anything? Each
#                                               against its int8 conversion, validation seeds
#                                               500,020-500,059 per variant, paired comparison
#                                               (docs/results/int8-paired.md); ISTAR_THREADS=1
#   bash scripts/realworld.sh int8-second       iSTAR's second look (800 new validation episodes,
#                                               500,060-500,139 per variant, pooled with the first,
#                                               97.5% interval; docs/results/int8-pooled.md)
#   bash scripts/realworld.sh rotscale          the rotation-scale experiment: `goal` on Place
#                                               (lid open), Stack and the two pours, 2,500 steps,
#                                               no DAgger, seeds 0 and 1, at three scale/weight
#                                               settings; validation seeds (15 per variant)
#   bash scripts/realworld.sh memory            the memory experiment: iSTAR with and without its
#                                               graph's memory across queries, beside `goal`, on
#                                               Place and Stack & Place (lid closed and open),
#                                               2,500 steps, no DAgger, seeds 0 and 1; validation
#                                               seeds (15 per variant)
#   bash scripts/realworld.sh layouts [SEED...]  iSTAR's layouts with the whole recipe on the full
#                                               suite (default seed 0): shared trunk, shared trunk
#                                               with the goal's states above it (--trunk-goal),
#                                               two instances; beside every goal and subs run;
#                                               validation seeds (10 per variant)
#   bash scripts/realworld.sh steps [SEED...]   does a longer run help? `goal` with the whole recipe
#                                               at 7,000 steps (the earlier default) and at the
#                                               recipe's 14,000 (DAgger at the same thirds of the
#                                               run), on the full suite (default seed 0);
#                                               validation seeds (10 per variant)
#   bash scripts/realworld.sh seeds [SEED...]   is the recipe reliable for iSTAR? More training
#                                               seeds of iSTAR (default 3 4) beside the table's
#                                               (every istar-small-s* in $ISTAR_RUNS), trained by
#                                               the same recipe; validation seeds (10 per variant)
#   bash scripts/realworld.sh phases [SEED...]  the recipe without its phase shifts (--phases 1),
#                                               DAgger kept: iSTAR (default seeds 1 2 3 4, in
#                                               $ISTAR_RUNS/phases1) beside the recipe's iSTAR runs
#                                               of the same seeds; validation seeds (10 per variant)
#   bash scripts/realworld.sh perception        the table's runs with a detector's view (istar
#                                               eval --perception camera) on the lid-conditioned
#                                               variants' test seeds (50 each), each run once
#                                               into docs/results/realworld-runs/perception/,
#                                               then the report and its episode-by-episode
#                                               comparison with the exact-perception records
#   bash scripts/realworld.sh budget            the training budget: iSTAR at the narrow width
#                                               (--size narrow) by the recipe, seed 0, beside
#                                               the table's small iSTAR seed 0; validation seeds
#                                               (10 per variant)
#   bash scripts/realworld.sh narrow-train [SEED...]
#                                               the three methods at the narrow width by the
#                                               recipe (default seeds 0 1 2), into $ISTAR_RUNS/budget
#   bash scripts/realworld.sh narrow-ablation   the recipe's ablation (rows a-c) at the narrow
#                                               width, `goal` seed 0
#   bash scripts/realworld.sh narrow-validate   which width is the recipe's: every narrow and small
#                                               run of the three methods on validation seeds (10
#                                               per variant)
#   bash scripts/realworld.sh focus [SEED...]   iSTAR at the narrow width with DAgger rounds that
#                                               play lid-closed Stack & Place three times as often
#                                               (default seeds 0 1 2), beside the narrow runs;
#                                               validation seeds (10 per variant, and 50 of
#                                               lid-closed Stack & Place)
#   bash scripts/realworld.sh narrow-steps      what the 30-minute budget costs: iSTAR at the narrow
#                                               width with 9,000 steps instead of 14,000 (seed 0,
#                                               DAgger at the same thirds), beside the narrow
#                                               table's iSTAR seed 0; validation seeds (10 per
#                                               variant)
#   bash scripts/realworld.sh rot-drift [SEED...]
#                                               lid-closed Stack & Place's tool turning away:
#                                               iSTAR narrow with rotation drift in the
#                                               demonstrations (default seeds 0 1), beside the
#                                               narrow table's; validation seeds
#   bash scripts/realworld.sh open-drift [SEED...]
#                                               the handle missed by 2 cm: iSTAR narrow with a
#                                               2.5 times larger translation drift where the
#                                               gripper is open (default seeds 0 1), beside the
#                                               narrow table's; validation seeds
#   bash scripts/realworld.sh narrow-report     those runs and the ablation's on the test seeds
#                                               (50 per variant), each once, into
#                                               docs/results/realworld-runs/narrow/, and
#                                               docs/results/realworld-narrow.md from them
#   bash scripts/realworld.sh memory-full [SEED...]
#                                               the same on the full suite with the whole recipe
#                                               (default seed 0): iSTAR with and without memory,
#                                               then goal and subs, at one commit; validation
#                                               seeds (10 per variant)
set -euo pipefail
cd "$(dirname "$0")/.."
# RUNS, ISTAR, run and two_lanes (scripts/runs.sh).
source scripts/runs.sh
TABLE="$RUNS/table"
# The recipe's phase shifts before they were dropped: every experiment measured with them.
P5="--phases 5"

# notes FILE: --notes FILE for istar eval where the notes are written, nothing before.
notes() { [ -f "$1" ] && printf '%s\n' --notes "$1"; return 0; }

# beside_narrow NAME TAG COMMAND SEED... -- FLAG...: iSTAR at the narrow width trained with the
# FLAGs for each SEED into $RUNS/NAME (two runs side by side), then played beside the narrow
# table's iSTAR runs of the same seeds, on validation seeds only: the suite (10 per variant)
# into docs/results/NAME, lid-closed Stack & Place alone (50) into NAME-stack-place, and its
# episodes query by query (10) into NAME-traces. Notes from docs/results/NAME-notes.md.
beside_narrow() {
  local name=$1 tag=$2 command=$3 s f
  shift 3
  local seeds=() flags=() weights=() traces=() jobs=()
  while [ $# -gt 0 ] && [ "$1" != -- ]; do seeds+=("$1"); shift; done
  [ $# -gt 0 ] && shift
  flags=("$@")
  for s in "${seeds[@]}"; do jobs+=("run '$RUNS/$name' istar $s --size narrow ${flags[*]}"); done
  two_lanes "${jobs[@]}"
  for s in "${seeds[@]}"; do
    f="$RUNS/budget/istar-narrow-s$s/model.istar"
    if [ -f "$f" ]; then weights+=("istar[narrow]=$f"); traces+=("istar[narrow,s$s]=$f"); fi
    f="$RUNS/$name/istar-narrow-s$s/model.istar"
    if [ -f "$f" ]; then weights+=("istar[narrow,$tag]=$f"); traces+=("istar[narrow,$tag,s$s]=$f"); fi
  done
  "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --threads "${ISTAR_THREADS:-2}" \
    --report "docs/results/$name" $(notes "docs/results/$name-notes.md") --command "$command"
  "$ISTAR" eval --weights "${weights[@]}" --variant stack-place-lid-closed --seed 500000 --episodes 50 \
    --threads "${ISTAR_THREADS:-2}" --report "docs/results/$name-stack-place" --command "$command"
  python3 scripts/stack-place-traces.py --istar "$ISTAR" --out "docs/results/$name-traces" "${traces[@]}"
}

# record REC NAME LABEL FILE COMMAND: the finished run FILE played once on the test seeds (50
# per variant) into the record REC/NAME.json; nothing where that record exists or the run has
# not finished. A retrained run's record must be deleted by hand before it is played again.
record() {
  local rec=$1 name=$2 label=$3 file=$4 command=$5
  [ -f "$rec/$name.json" ] && return
  [ -f "$file" ] || return 0
  mkdir -p "$rec"
  "$ISTAR" eval --weights "$label=$file" --episodes 50 --report "$rec/$name" --command "$command" --json > /dev/null
  rm -f "$rec/$name.md"
  echo "recorded: $rec/$name.json" >&2
}

# table_records REC: sets `records` to REC's records, the three methods' first, then the
# recipe ablation's rows.
table_records() {
  records=()
  local m f
  for m in istar subs goal; do
    for f in "$1/$m"-s*.json; do [ -f "$f" ] && records+=("$f"); done
  done
  for f in "$1"/goal-ablation-*.json; do [ -f "$f" ] && records+=("$f"); done
  return 0
}

case "${1:-}" in
  train)
    shift
    seeds=("${@:-0 1 2}")
    jobs=()
    for s in ${seeds[*]}; do for m in istar goal subs; do jobs+=("run '$TABLE' $m $s"); done; done
    two_lanes "${jobs[@]}"
    ;;
  train-phases5)
    shift
    seeds=("${@:-0 1 2}")
    jobs=()
    for s in ${seeds[*]}; do for m in istar goal subs; do jobs+=("run '$RUNS' $m $s $P5"); done; done
    two_lanes "${jobs[@]}"
    ;;
  ablation)
    # Rows a and b add scale to the earlier recipe; the recipe itself (b plus DAgger) is `goal`'s
    # seed-0 run of `train` (its test record, docs/results/realworld-runs/goal-s0.json, where one
    # is). Row c adds the phase shifts to b, which the recipe leaves out (docs/results/phases.md).
    jobs=(
      "run '$RUNS/ablation-a' goal 0 --demos paper --steps 1500 --lanes 32 --bptt 1 --phases 1 --drift-share 0.5 --dagger 0 --rot-scale 10"
      "run '$RUNS/ablation-b' goal 0 --phases 1 --dagger 0"
      "run '$RUNS/ablation-c' goal 0 --phases 5 --dagger 0"
    )
    [ -f docs/results/realworld-runs/goal-s0.json ] || jobs+=("run '$TABLE' goal 0")
    two_lanes "${jobs[@]}"
    ;;
  ship | ship-phases5)
    # The shipped weights are the seed-0 runs: resuming a finished run only writes its copy.
    # ship-phases5 ships the earlier recipe's run instead (how the files shipped before
    # 2026-12-24 were made; every shipped file is of the recipe since).
    from="$TABLE" flags=() what=$1
    [ "$what" = ship-phases5 ] && from="$RUNS" flags=($P5)
    shift
    methods=("${@:-istar goal subs}")
    for m in ${methods[*]}; do
      run "$from" $m 0 "${flags[@]}"
      RAYON_NUM_THREADS=1 "$ISTAR" train --method $m --seed 0 --out "$from" --demo-cache "$RUNS/demos" "${flags[@]}" --resume --ship weights --json > /dev/null
      # Every method ships in int8, converted from the half-precision file (the file
      # docs/results/int8-paired.md measured: goal and subs passed the rule there; iSTAR passed
      # it on its second look, docs/results/int8-pooled.md).
      if [ "$what" = ship ]; then
        "$ISTAR" model convert --weights weights/$m-small.istar --out weights/$m-small.int8.tmp --to int8-block32 > /dev/null
        mv weights/$m-small.int8.tmp weights/$m-small.istar
      fi
    done
    ;;
  ship-check)
    # Choices are made here, on validation seeds: does int8 cost the recipe's seed-0 runs
    # anything, and how do they compare with the files they replace (the same seeds' figures of
    # those files are in docs/results/int8-validation-f16.md)?
    out="$TABLE/ship-check"
    mkdir -p "$out"
    weights=()
    for m in istar goal subs; do
      f="$TABLE/$m-small-s0/model.istar"
      [ -f "$f" ] || continue
      "$ISTAR" model convert --weights "$f" --out "$out/$m-f16.istar" --to f16 > /dev/null
      "$ISTAR" model convert --weights "$f" --out "$out/$m-int8.istar" --to int8-block32 > /dev/null
      weights+=("$m=$out/$m-f16.istar" "$m[int8]=$out/$m-int8.istar")
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/ship-check \
      $(notes docs/results/ship-check-notes.md) --command "bash scripts/realworld.sh ship-check"
    ;;
  int8)
    # Does int8 cost the shipped files anything? Each half-precision file as `ship` writes it
    # (the seed-0 run's, converted) against its int8 conversion (one scale per 32, `istar model convert`), on validation seeds
    # that no choice used before (500,020–500,059 per variant, 400 episodes a file), compared
    # pair by pair (scripts/paired.py). The rule, set before they were played: a method ships
    # in int8 where the upper end of the paired 95% interval of (half precision − int8) is
    # below 3 points.
    out="$TABLE/int8-check"
    mkdir -p "$out"
    weights=() pairs=()
    for m in istar goal subs; do
      f="$out/$m-f16.istar"
      [ -f "$TABLE/$m-small-s0/model.istar" ] || continue
      "$ISTAR" model convert --weights "$TABLE/$m-small-s0/model.istar" --out "$f" --to f16 > /dev/null
      "$ISTAR" model convert --weights "$f" --out "$out/$m-int8.istar" --to int8-block32 > /dev/null
      weights+=("$m=$f" "$m[int8]=$out/$m-int8.istar")
      pairs+=("$m:$m[int8]")
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500020 --episodes 40 --threads "${ISTAR_THREADS:-1}" \
      --report docs/results/int8-check $(notes docs/results/int8-check-notes.md) --command "bash scripts/realworld.sh int8"
    python3 scripts/paired.py docs/results/int8-check.json "${pairs[@]}" --out docs/results/int8-paired
    ;;
  int8-second)
    # The second look, for iSTAR, the one method whose first look missed the rule (upper end 3.4
    # points). Its rule, set on 2026-12-24 before any of these episodes was played: 800 new
    # paired episodes (validation seeds 500,060-500,139 per variant), pooled with the first
    # look's 400; iSTAR ships in int8 where the upper end of the pooled paired 97.5% interval of
    # (half precision - int8) is below 3 points. Bonferroni over the two looks: the chance of
    # shipping a file that truly loses 3 points or more stays below 2.5% + 1.25%.
    out="$TABLE/int8-check"
    mkdir -p "$out"
    "$ISTAR" model convert --weights "$TABLE/istar-small-s0/model.istar" --out "$out/istar-f16.istar" --to f16 > /dev/null
    "$ISTAR" model convert --weights "$out/istar-f16.istar" --out "$out/istar-int8.istar" --to int8-block32 > /dev/null
    "$ISTAR" eval --weights istar="$out/istar-f16.istar" "istar[int8]=$out/istar-int8.istar" --seed 500060 --episodes 80 \
      --threads "${ISTAR_THREADS:-1}" --report docs/results/int8-second --command "bash scripts/realworld.sh int8-second"
    python3 scripts/paired.py docs/results/int8-check.json 'istar:istar[int8]' --also docs/results/int8-second.json \
      --level 0.975 --out docs/results/int8-pooled
    ;;
  rotscale)
    # Does the size of what the head regresses (--rot-scale) or the cost of a rotation error
    # (--w-rot) decide whether pouring is learned? Choices are made here, on validation seeds.
    out="$RUNS/rotscale" v=place-lid-open,stack,pour-cup-to-cup,pour-cup-to-container
    common="--variants $v --steps 2500 --dagger 0 $P5"
    jobs=()
    for s in 0 1; do
      jobs+=("run '$out/rot10' goal $s $common --rot-scale 10" "run '$out/rot1w10' goal $s $common --rot-scale 1 --w-rot 10" "run '$out/rot1' goal $s $common --rot-scale 1")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for row in rot10 rot1w10 rot1; do
      for f in "$out/$row"/goal-small-s*/model.istar; do [ -f "$f" ] && weights+=("goal[$row]=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --variant "$v" --seed 500000 --episodes 15 --report docs/results/rotation-scale \
      --notes docs/results/rotation-scale-notes.md --command "bash scripts/realworld.sh rotscale"
    ;;
  memory)
    # Does iSTAR's recurrence (eq. 3's h_{t-1} and a_{t-1}, carried across queries) help or hurt
    # closed-loop success where the scene decides the plan? Choices are made here, on
    # validation seeds.
    out="$RUNS/memory" v=place-lid-closed,place-lid-open,stack-place-lid-closed,stack-place-lid-open
    common="--variants $v --steps 2500 --dagger 0 $P5"
    jobs=()
    for s in 0 1; do
      jobs+=("run '$out/memory' istar $s $common" "run '$out/no-memory' istar $s $common --no-memory" "run '$out/goal' goal $s $common")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for row in memory no-memory goal; do
      for f in "$out/$row"/*-small-s*/model.istar; do [ -f "$f" ] && weights+=("$row=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --variant "$v" --seed 500000 --episodes 15 --report docs/results/memory \
      --notes docs/results/memory-notes.md --command "bash scripts/realworld.sh memory"
    ;;
  memory-full)
    shift
    seeds=("${@:-0}")
    out="$RUNS/memory-full"
    jobs=()
    for s in ${seeds[*]}; do
      jobs+=("run '$out/memory' istar $s $P5" "run '$out/no-memory' istar $s --no-memory $P5" "run '$out/goal' goal $s $P5" "run '$out/subs' subs $s $P5")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for row in memory no-memory goal subs; do
      for f in "$out/$row"/*-small-s*/model.istar; do [ -f "$f" ] && weights+=("$row=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/memory-full \
      --notes docs/results/memory-full-notes.md --command "bash scripts/realworld.sh memory-full"
    ;;
  seeds)
    # The table's three iSTAR seeds spread over 49–92%: is its third seed the exception or the
    # rule? Further seeds in a folder of their own (the report plays only $RUNS/*-small-s*),
    # every iSTAR run of the recipe on validation seeds; no test seed is played.
    shift
    seeds=("${@:-3 4}")
    out="$RUNS/seeds"
    jobs=()
    for s in ${seeds[*]}; do jobs+=("run '$out' istar $s $P5"); done
    two_lanes "${jobs[@]}"
    weights=()
    for f in "$RUNS"/istar-small-s*/model.istar "$out"/istar-small-s*/model.istar; do
      [ -f "$f" ] && weights+=("istar=$f")
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/istar-seeds \
      $(notes docs/results/istar-seeds-notes.md) --command "bash scripts/realworld.sh seeds ${seeds[*]}"
    ;;
  phases)
    # The ablation (goal, seed 0, test seeds) lost 22 points to the phase shifts without DAgger
    # and won 19 back with it: is the recipe better without them, and are iSTAR's seeds closer
    # together? The same recipe but --phases 1, on the seeds of the recipe's own iSTAR runs
    # (in $RUNS and $RUNS/seeds); choices are made here, on validation seeds.
    shift
    seeds=("${@:-1 2 3 4}")
    out="$RUNS/phases1"
    jobs=()
    for s in ${seeds[*]}; do
      jobs+=("run '$out' istar $s --phases 1")
      # The recipe's run of the same seed, where neither the table nor `seeds` trained it.
      [ -f "$RUNS/istar-small-s$s/model.istar" ] || jobs+=("run '$RUNS/seeds' istar $s $P5")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for s in ${seeds[*]}; do
      for f in "$RUNS/istar-small-s$s/model.istar" "$RUNS/seeds/istar-small-s$s/model.istar"; do
        [ -f "$f" ] && weights+=("istar=$f")
      done
      f="$out/istar-small-s$s/model.istar"
      [ -f "$f" ] && weights+=("istar[phases1]=$f")
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/phases \
      $(notes docs/results/phases-notes.md) --command "bash scripts/realworld.sh phases ${seeds[*]}"
    ;;
  perception)
    # Does structure help more when the scene says less? Each of the table's runs, played once
    # with a detector's view (Perception::CAMERA, fixed before it was first used) on the
    # lid-conditioned variants' test seeds: the same episodes as its exact-perception record in
    # docs/results/realworld-runs/, compared episode by episode (scripts/perception.py); no
    # choice is made from it. The earlier recipe's runs: docs/results/perception-phases5.md.
    v=place-lid-closed,place-lid-open,stack-place-lid-closed,stack-place-lid-open,place-and-close
    rec=docs/results/realworld-runs/perception
    mkdir -p "$rec"
    for m in istar goal subs; do
      for f in "$TABLE"/$m-small-s*/model.istar; do
        [ -f "$f" ] || continue
        d="${f%/model.istar}"
        name="$m-s${d##*-s}"
        [ -f "$rec/$name.json" ] && continue
        "$ISTAR" eval --weights "$m=$f" --variant "$v" --episodes 50 --perception camera --report "$rec/$name" \
          --command "bash scripts/realworld.sh perception" --json > /dev/null
        rm -f "$rec/$name.md"
        echo "recorded: $rec/$name.json" >&2
      done
    done
    records=()
    for m in istar goal subs; do
      for f in "$rec/$m"-s*.json; do [ -f "$f" ] && records+=("$f"); done
    done
    "$ISTAR" eval --recorded "${records[@]}" --variant "$v" --episodes 50 --perception camera --report docs/results/perception \
      $(notes docs/results/perception-notes.md) --command "bash scripts/realworld.sh perception"
    python3 scripts/perception.py --camera "$rec" --exact docs/results/realworld-runs --out docs/results/perception-paired
    ;;
  budget)
    # Issue 19's budget (a run in 30 minutes on one core): iSTAR at the narrow width (d_model
    # 128, `--size narrow`), trained by the recipe on seed 0, beside the table's iSTAR seed 0 of
    # the small width; validation seeds (10 per variant). The run's time is in its JSON
    # ($RUNS/budget/train-istar-narrow-s0.json), the steps/s of both widths in istar bench's.
    run "$RUNS/budget" istar 0 --size narrow
    "$ISTAR" eval --weights "istar[narrow]=$RUNS/budget/istar-narrow-s0/model.istar" "istar=$TABLE/istar-small-s0/model.istar" \
      --seed 500000 --episodes 10 --report docs/results/budget $(notes docs/results/budget-notes.md) \
      --command "bash scripts/realworld.sh budget"
    ;;
  narrow-train)
    # The recipe's three methods at the narrow width (--size narrow), the budget's width: every
    # method and seed (default 0 1 2) into $RUNS/budget, beside the budget's iSTAR seed 0, two
    # runs side by side, one thread each. Same recipe, code, demonstrations and seeds as the
    # table's small runs; only the width differs.
    shift
    seeds=("${@:-0 1 2}")
    jobs=()
    for m in istar goal subs; do for s in ${seeds[*]}; do jobs+=("run '$RUNS/budget' $m $s --size narrow"); done; done
    two_lanes "${jobs[@]}"
    ;;
  narrow-ablation)
    # The recipe's ablation (rows a-c of `ablation`) at the narrow width, on `goal` seed 0, into
    # $RUNS/budget/ablation-{a,b,c}; the recipe's own row is the narrow table's `goal` seed 0.
    n="--size narrow"
    jobs=(
      "run '$RUNS/budget/ablation-a' goal 0 $n --demos paper --steps 1500 --lanes 32 --bptt 1 --phases 1 --drift-share 0.5 --dagger 0 --rot-scale 10"
      "run '$RUNS/budget/ablation-b' goal 0 $n --phases 1 --dagger 0"
      "run '$RUNS/budget/ablation-c' goal 0 $n --phases 5 --dagger 0"
      "run '$RUNS/budget' goal 0 $n"
    )
    two_lanes "${jobs[@]}"
    ;;
  narrow-validate)
    # Which width is the recipe's? Choices are made here, on validation seeds (10 per variant):
    # every narrow run beside every small run of the table, the three methods.
    weights=()
    for m in istar goal subs; do
      for f in "$RUNS"/budget/$m-narrow-s*/model.istar; do [ -f "$f" ] && weights+=("$m[narrow]=$f"); done
      for f in "$TABLE"/$m-small-s*/model.istar; do [ -f "$f" ] && weights+=("$m=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --threads "${ISTAR_THREADS:-2}" \
      --report docs/results/narrow-validation $(notes docs/results/narrow-validation-notes.md) \
      --command "bash scripts/realworld.sh narrow-validate"
    ;;
  focus)
    # Lid-closed Stack & Place, the longest variant, is the one below the issue's 60% floor at
    # both widths. Does DAgger learn it if its rounds play it three times as often (90 episodes
    # of it, 30 of every other variant)? iSTAR at the narrow width (default seeds 0 1 2) into
    # $RUNS/focus, beside the narrow table's iSTAR runs of the same seeds. Choices are made
    # here, on validation seeds: the suite (10 per variant, 500,000-500,009) and lid-closed
    # Stack & Place alone (50, 500,000-500,049).
    shift
    seeds=("${@:-0 1 2}")
    jobs=()
    for s in ${seeds[*]}; do jobs+=("run '$RUNS/focus' istar $s --size narrow --dagger-episodes 30,stack-place-lid-closed=90"); done
    two_lanes "${jobs[@]}"
    weights=()
    for s in ${seeds[*]}; do
      for f in "$RUNS/budget/istar-narrow-s$s/model.istar"; do [ -f "$f" ] && weights+=("istar[narrow]=$f"); done
      for f in "$RUNS/focus/istar-narrow-s$s/model.istar"; do [ -f "$f" ] && weights+=("istar[narrow,focus]=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --threads "${ISTAR_THREADS:-2}" \
      --report docs/results/focus $(notes docs/results/focus-notes.md) --command "bash scripts/realworld.sh focus ${seeds[*]}"
    "$ISTAR" eval --weights "${weights[@]}" --variant stack-place-lid-closed --seed 500000 --episodes 50 \
      --threads "${ISTAR_THREADS:-2}" --report docs/results/focus-stack-place --command "bash scripts/realworld.sh focus ${seeds[*]}"
    ;;
  rot-drift)
    # Lid-closed Stack & Place's failures hover by the lid's handle while the tool turns away
    # (0.5-1.6 rad, `focus-traces.md`): the policy's small rotation errors add up, and neither
    # the demonstrations (their drift is a translation) nor the re-planned expert (it carried a
    # held object at whatever tilt it found) ever showed a turned tool brought back. Rotation
    # drift in the demonstrations (--demo-rot-noise, radians per axis and chunk) with the expert
    # that levels the tool, iSTAR at the narrow width (default seeds 0 1) into $RUNS/rot-drift,
    # beside the narrow table's iSTAR runs of the same seeds. Needs a binary that has the flag
    # (ISTAR_BIN of this commit or later). Choices are made here, on validation seeds: the suite
    # (10 per variant), lid-closed Stack & Place alone (50) and its traces (10).
    shift
    seeds=("${@:-0 1}")
    beside_narrow rot-drift rot-drift "bash scripts/realworld.sh rot-drift ${seeds[*]}" ${seeds[*]} -- \
      --demo-rot-noise "${ROT_NOISE:-0.1}"
    ;;
  open-drift)
    # The same failures begin earlier: after the long move from the stack the policy misses
    # the lid's handle by about 2 cm, and its descent does not correct it, where the
    # demonstrations' translation drift (6 mm per chunk) never shows a correction that large.
    # A larger drift in every chunk breaks the demonstrations instead (at --demo-noise 0.015,
    # 330 of the 2,400 fail and are left out, 73 of lid-closed Stack & Place's 200), so the
    # larger drift is only where the gripper is open: --demo-open-noise 0.015 (OPEN_NOISE),
    # 6 mm as before while an object is held. iSTAR at the narrow width (default seeds 0 1)
    # into $RUNS/open-drift, beside the narrow table's iSTAR runs of the same seeds. Choices
    # are made here, on validation seeds: the suite (10 per variant), lid-closed Stack & Place
    # alone (50) and its traces (10).
    shift
    seeds=("${@:-0 1}")
    beside_narrow open-drift "open-drift-${OPEN_NOISE:-0.015}" "bash scripts/realworld.sh open-drift ${seeds[*]}" ${seeds[*]} -- \
      --demo-open-noise "${OPEN_NOISE:-0.015}"
    ;;
  narrow-steps)
    # The budget asks for a run in 30 minutes on one core; the narrow width's 14,000 steps take
    # about 39 minutes beside another run, DAgger 7-8 more. What do the steps that fit cost?
    # iSTAR, seed 0, 9,000 steps (DAgger's two rounds at the same thirds of the run) into
    # $RUNS/steps-narrow, beside the narrow table's 14,000-step run of the same seed.
    # Choices are made here, on validation seeds (10 per variant).
    run "$RUNS/steps-narrow" istar 0 --size narrow --steps 9000
    "$ISTAR" eval --weights "istar[narrow,14000]=$RUNS/budget/istar-narrow-s0/model.istar" \
      "istar[narrow,9000]=$RUNS/steps-narrow/istar-narrow-s0/model.istar" --seed 500000 --episodes 10 \
      --threads "${ISTAR_THREADS:-2}" --report docs/results/narrow-steps $(notes docs/results/narrow-steps-notes.md) \
      --command "bash scripts/realworld.sh narrow-steps"
    ;;
  narrow-report)
    # Each finished narrow run played on the test seeds once (50 per variant), into
    # docs/results/realworld-runs/narrow/, and the report from every record there
    # (docs/results/realworld-narrow.md). No choice is made from it.
    rec=docs/results/realworld-runs/narrow cmd="bash scripts/realworld.sh narrow-report"
    for m in istar goal subs; do
      for f in "$RUNS"/budget/$m-narrow-s*/model.istar; do
        d="${f%/model.istar}"
        record "$rec" "$m-s${d##*-s}" "$m" "$f" "$cmd"
      done
    done
    for row in a:paper-1500 b:+scale c:+phases; do
      record "$rec" "goal-ablation-${row%%:*}-s0" "goal[${row#*:}]" "$RUNS/budget/ablation-${row%%:*}/goal-narrow-s0/model.istar" "$cmd"
    done
    table_records "$rec"
    "$ISTAR" eval --recorded "${records[@]}" --episodes 50 --report docs/results/realworld-narrow \
      $(notes docs/results/realworld-narrow-notes.md) --command "bash scripts/realworld.sh narrow-report"
    ;;
  layouts)
    # Which of iSTAR's layouts acts best with the whole recipe on the full suite: the shared
    # trunk (the default), the shared trunk whose upper layers also continue the goal prompt's
    # states (--trunk-goal), and two whole instances (--layout separate). Choices are made
    # here, on validation seeds (10 per variant); every `goal` and `subs` run of the default
    # recipe in $RUNS stands beside them, whose seeds show how far one seed moves a method.
    shift
    seeds=("${@:-0}")
    out="$RUNS/layouts"
    jobs=()
    for s in ${seeds[*]}; do
      jobs+=("run '$out/shared' istar $s $P5" "run '$out/trunk-goal' istar $s --trunk-goal $P5" "run '$out/separate' istar $s --layout separate $P5")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for row in shared trunk-goal separate; do
      for f in "$out/$row"/istar-small-s*/model.istar; do [ -f "$f" ] && weights+=("istar[$row]=$f"); done
    done
    for m in goal subs; do
      for f in "$RUNS"/$m-small-s*/model.istar; do [ -f "$f" ] && weights+=("$m=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/layouts \
      $(notes docs/results/layouts-notes.md) --command "bash scripts/realworld.sh layouts ${seeds[*]}"
    ;;
  steps)
    # Is the recipe's budget the limit? The same `goal` run (same demonstrations, same seed) at
    # 7,000 steps, the default when this was asked, and at twice that, the default since.
    # Choices are made here, on validation seeds.
    shift
    seeds=("${@:-0}")
    jobs=()
    for s in ${seeds[*]}; do
      jobs+=("run '$RUNS/steps-7000' goal $s --steps 7000 $P5" "run '$RUNS' goal $s $P5")
    done
    two_lanes "${jobs[@]}"
    weights=()
    for f in "$RUNS"/steps-7000/goal-small-s*/model.istar; do [ -f "$f" ] && weights+=("goal[7000]=$f"); done
    for f in "$RUNS"/goal-small-s*/model.istar; do [ -f "$f" ] && weights+=("goal[14000]=$f"); done
    # shellcheck disable=SC2046
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/steps \
      $(notes docs/results/steps-notes.md) --command "bash scripts/realworld.sh steps ${seeds[*]}"
    ;;
  validate)
    weights=()
    for m in istar subs goal; do
      for f in "$TABLE"/$m-small-s*/model.istar; do [ -f "$f" ] && weights+=("$m=$f"); done
    done
    "$ISTAR" eval --weights "${weights[@]}" --seed 500000 --episodes 10 --report docs/results/realworld-validation \
      --notes docs/results/realworld-validation-notes.md --command "bash scripts/realworld.sh validate"
    ;;
  report)
    # Each finished run is played on the test seeds once, into a record of its own in
    # docs/results/realworld-runs/ (committed); the report joins every record, so that its rows
    # keep the seeds of runs trained in earlier sessions or on other machines. A retrained run's
    # record must be deleted by hand before it is played again.
    rec=docs/results/realworld-runs cmd="bash scripts/realworld.sh report"
    for m in istar subs goal; do
      for f in "$TABLE"/$m-small-s*/model.istar; do
        d="${f%/model.istar}"
        record "$rec" "$m-s${d##*-s}" "$m" "$f" "$cmd"
      done
    done
    for row in a:paper-1500 b:+scale c:+phases; do
      record "$rec" "goal-ablation-${row%%:*}-s0" "goal[${row#*:}]" "$RUNS/ablation-${row%%:*}/goal-small-s0/model.istar" "$cmd"
    done
    table_records "$rec"
    "$ISTAR" eval --recorded "${records[@]}" --episodes 50 --report docs/results/realworld \
      --notes docs/results/realworld-notes.md --command "bash scripts/realworld.sh report"
    # The table of the recipe before it dropped the phase shifts, from its runs' records, with
    # the ablation, whose notes it holds.
    records=()
    for m in istar subs goal; do
      for f in "$rec/phases5/$m"-s*.json; do [ -f "$f" ] && records+=("$f"); done
    done
    if [ ${#records[@]} -gt 0 ]; then
      for f in "$rec"/goal-ablation-*.json; do [ -f "$f" ] && records+=("$f"); done
      "$ISTAR" eval --recorded "${records[@]}" --episodes 50 --report docs/results/realworld-phases5 \
        --notes docs/results/realworld-phases5-notes.md --command "bash scripts/realworld.sh report"
    fi
    ;;
  *)
    sed -n '2,/^set -euo/p' "$0" | grep '^#' >&2
    exit 2
    ;;
esac
