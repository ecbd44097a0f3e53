#!/usr/bin/env bash
# CI of the Python package `diffcbf`: format, lint and document the binding crate, install
# the package from this folder into a fresh venv the way a user does (`pip install ./python`:
# pip fetches maturin, cargo fetches the crates), regenerate the Rust reference from the
# current sources and run pytest against the installed package. Most of the time is the
# release build of the extension.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
python="${PYTHON:-python3}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

cd "$here"
cargo fmt --manifest-path Cargo.toml --check
cargo clippy --quiet --manifest-path Cargo.toml --all-targets -- -D warnings
RUSTDOCFLAGS="-D warnings" cargo doc --quiet --no-deps --document-private-items --manifest-path Cargo.toml

"$python" -m venv "$work/venv"
"$work/venv/bin/pip" install --progress-bar off "$here" pytest

# Same profile and target dir as the wheel just built, so only the example itself compiles.
cargo run --quiet --release --manifest-path Cargo.toml --example rust_reference \
    > "$work/rust_reference.json"

# The venv's pytest (not `python -m pytest`), so the source folder `diffcbf/` beside the
# tests never shadows the installed package.
DIFFCBF_RUST_REFERENCE="$work/rust_reference.json" "$work/venv/bin/pytest" -q -p no:cacheprovider tests
