#!/usr/bin/env bash
# The whole test suite: set-up, the habits (formatting, clippy without warnings, for the native
# workspace and the web crate), the web crate's wasm tests, then every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
cargo fmt --all --check
(cd web && cargo fmt --check)
(cd fuzz && cargo fmt --check)
cargo clippy --workspace --all-targets --locked -- -D warnings
# The web crate is built for wasm32 only; its own target folder, as scripts/build-web.sh uses.
CARGO_TARGET_DIR="$CARGO_TARGET_DIR/web" cargo clippy --manifest-path web/Cargo.toml --target wasm32-unknown-unknown --all-targets --locked -- -D warnings
# The web crate's own tests (web/tests/), in wasm under Node through wasm-bindgen's test runner
# (installed by setup.sh beside wasm-bindgen); the CPU-only build, as the page loads first.
(cd web && CARGO_TARGET_DIR="$CARGO_TARGET_DIR/web" \
  CARGO_TARGET_WASM32_UNKNOWN_UNKNOWN_RUNNER="${ISTAR_TOOLS:-$HOME/.cache/istar-tools}/bin/wasm-bindgen-test-runner" \
  cargo test --target wasm32-unknown-unknown --no-default-features --locked)
cargo test --workspace --locked
