#!/usr/bin/env bash
# The whole test suite: set-up, the habits (formatting, clippy without warnings, for the native
# workspace and the web crate), then every test of the workspace.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$PWD/target}"
cargo fmt --all --check
(cd web && cargo fmt --check)
(cd fuzz && cargo fmt --check)
cargo clippy --workspace --all-targets --locked -- -D warnings
# The web crate is built for wasm32 only; its own target folder, as scripts/build-web.sh uses.
CARGO_TARGET_DIR="$CARGO_TARGET_DIR/web" cargo clippy --manifest-path web/Cargo.toml --target wasm32-unknown-unknown --locked -- -D warnings
cargo test --workspace --locked
