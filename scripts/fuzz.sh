#!/usr/bin/env bash
# Fuzzes the RTDE decoder (fuzz/fuzz_targets/rtde_decode.rs) with libFuzzer through cargo-fuzz:
# arbitrary bytes must never panic, and no input may make it allocate more than 16 MB at once.
# Not part of the test suite: it needs a nightly toolchain (installed here if missing).
#   ISTAR_FUZZ_SECONDS=600   how long to run
#   ISTAR_TOOLS=DIR          where cargo-fuzz is installed (default ~/.cache/istar-tools)
set -euo pipefail
ROOT="$(cd "$(dirname "$0")/.." && pwd)"
TOOLS="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}"
SECONDS_TO_RUN="${ISTAR_FUZZ_SECONDS:-600}"
rustup toolchain list | grep -q '^nightly' || rustup toolchain install nightly --profile minimal
[ -x "$TOOLS/bin/cargo-fuzz" ] || cargo install cargo-fuzz --locked --root "$TOOLS"
CORPUS="${CARGO_TARGET_DIR:-$ROOT/target}/fuzz-corpus/rtde_decode"
mkdir -p "$CORPUS"
cd "$ROOT/fuzz"
RUSTUP_TOOLCHAIN=nightly CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$ROOT/target}/fuzz" \
  "$TOOLS/bin/cargo-fuzz" fuzz run rtde_decode "$CORPUS" -- \
  -max_total_time="$SECONDS_TO_RUN" -malloc_limit_mb=16 -max_len=70000 -print_final_stats=1
