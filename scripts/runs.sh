# Sourced by the experiment scripts (realworld.sh, structure.sh): where runs live, which binary
# trains them, and how one run is trained and two are run side by side. Not a command itself.
RUNS="${ISTAR_RUNS:-/var/tmp/istar-runs}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/istar-ci-target}"
# ISTAR_BIN runs a binary built before (a copy, so that rebuilding the clone mid-experiment does
# not change the runs still to start); by default the clone's release build.
if [ -n "${ISTAR_BIN:-}" ]; then
  ISTAR="$ISTAR_BIN"
else
  ISTAR="$CARGO_TARGET_DIR/release/istar"
  cargo build --release --locked -p istar-core --bin istar >&2
fi

# run OUT METHOD SEED [train flags...]: trains one run to its end (resuming a checkpoint) into
# OUT/METHOD-SIZE-sSEED (SIZE from a `--size SIZE` among the flags, small by default), with the
# demonstrations cached in $RUNS/demos.
run() {
  local out=$1 method=$2 seed=$3; shift 3
  local size=small args=("$@") i
  for ((i = 0; i + 1 < ${#args[@]}; i++)); do [ "${args[$i]}" = --size ] && size="${args[$((i + 1))]}"; done
  local dir="$out/$method-$size-s$seed" log="$out/train-$method-s$seed"
  [ "$size" != small ] && log="$out/train-$method-$size-s$seed"
  if [ -f "$dir/model.istar" ]; then echo "done: $dir" >&2; return; fi
  local resume=()
  [ -f "$dir/checkpoint/progress.json" ] && resume=(--resume)
  mkdir -p "$out"
  RAYON_NUM_THREADS=1 "$ISTAR" train --method "$method" --seed "$seed" --out "$out" --demo-cache "$RUNS/demos" "${resume[@]}" "$@" --json \
    > "$log.json" 2> "$log.log"
  echo "trained: $dir" >&2
}

# Two at a time: the jobs of a list run in two lanes.
two_lanes() {
  local jobs=("$@") pids=()
  for lane in 0 1; do
    (for ((i = lane; i < ${#jobs[@]}; i += 2)); do eval "${jobs[$i]}"; done) &
    pids+=($!)
  done
  wait "${pids[@]}"
}
