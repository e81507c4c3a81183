#!/usr/bin/env bash
# Fuzzes every parser that reads from outside with libFuzzer through cargo-fuzz (the targets
# of fuzz/fuzz_targets/, each one property of fuzz/checks.rs): arbitrary input must never
# panic, no input may allocate more than 16 MB at once, and what does not parse is refused
# with a message. The test suite runs the same checks briefly on stable (tests/fuzz.rs); this
# is the long run. It needs a nightly toolchain (installed here if missing).
#   bash scripts/fuzz.sh [TARGET...]     default: every target
#   ISTAR_FUZZ_RUNS=1000000              inputs per target (libFuzzer's -runs)
#   ISTAR_FUZZ_SECONDS=3600              a time limit per target as well
#   ISTAR_FUZZ_REPORT=PATH               one JSON line per target is appended there
#                                        (default $CARGO_TARGET_DIR/fuzz/report.jsonl)
#   ISTAR_TOOLS=DIR                      where cargo-fuzz is installed (default ~/.cache/istar-tools)
# A crash leaves its input under fuzz/artifacts/<target>/; the run goes on with the next target
# and the script exits 1 at the end.
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
TOOLS="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}"
RUNS="${ISTAR_FUZZ_RUNS:-1000000}"
SECONDS_TO_RUN="${ISTAR_FUZZ_SECONDS:-3600}"
TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}/fuzz"
REPORT="${ISTAR_FUZZ_REPORT:-$TARGET_DIR/report.jsonl}"
ALL=(rtde_decode weights prompt_text observation_json ur3_server vima_prompt)
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=("${ALL[@]}")
rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
[ -x "$TOOLS/bin/cargo-fuzz" ] || cargo install cargo-fuzz --locked --root "$TOOLS"
mkdir -p "$TARGET_DIR" "$(dirname "$REPORT")"
cd "$ROOT/fuzz"
failed=0
for t in "${TARGETS[@]}"; do
  corpus="$TARGET_DIR/corpus/$t"
  mkdir -p "$corpus"
  [ -d "corpus/$t" ] && cp -n corpus/"$t"/* "$corpus"/ 2>/dev/null || true
  log="$TARGET_DIR/$t.log"
  start=$(date +%s)
  set +e
  # Leaks are not the property (and LeakSanitizer cannot run where ptrace is blocked).
  ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=0}" RUSTUP_TOOLCHAIN=nightly CARGO_TARGET_DIR="$TARGET_DIR" \
    "$TOOLS/bin/cargo-fuzz" fuzz run "$t" "$corpus" -- \
    -runs="$RUNS" -max_total_time="$SECONDS_TO_RUN" -malloc_limit_mb=16 -rss_limit_mb=2048 \
    -max_len=70000 -timeout=10 -print_final_stats=1 >"$log" 2>&1
  rc=$?
  set -e
  secs=$(( $(date +%s) - start ))
  fuzz_stat() { { grep -o "stat::$1: *[0-9]*" "$log" || true; } | grep -o '[0-9]*$' | tail -1; }
  units=$(fuzz_stat number_of_executed_units)
  peak=$(fuzz_stat peak_rss_mb)
  crash=$({ grep -o "Test unit written to [^ ]*" "$log" || true; } | sed 's/Test unit written to //' | tail -1)
  result=ok
  if [ "$rc" -ne 0 ]; then result=crash; failed=1; fi
  printf '{"target":"%s","result":"%s","inputs":%s,"seconds":%s,"peak_rss_mb":%s,"corpus_files":%s,"crash":"%s","date":"%s"}\n' \
    "$t" "$result" "${units:-0}" "$secs" "${peak:-0}" "$(ls "$corpus" | wc -l)" "${crash:-}" "$(date -u +%FT%TZ)" | tee -a "$REPORT"
  [ "$result" = ok ] || tail -40 "$log" >&2
done
exit $failed
