#!/usr/bin/env bash
# The Python package's tests: builds the package into a throwaway virtual
# environment (`pip install ./python`, maturin from PyPI, as a user
# installs it), with pytest, numpy, laspy and Dask, and runs python/tests
# against the release `msdenoise` binary (the CLI the package must equal).
#
#   python/run_tests.sh [PYTEST ARGS...]
#
# .ci/run runs it after `cargo test --workspace`. Everything comes from
# PyPI; the venv is removed at the end.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
# shellcheck source=tools/common.sh
. "$root/tools/common.sh"
cargo build --release --quiet --manifest-path "$root/Cargo.toml" --bin msdenoise
venv="$(mktemp -d)"
trap 'rm -rf "$venv"' EXIT
python3 -m venv "$venv"
"$venv/bin/python" -m pip install --quiet "$here" pytest numpy laspy dask distributed
cd "$here/tests"
MSDENOISE_BIN_DIR="$(target_dir "$root")/release" "$venv/bin/python" -m pytest -q "$@"
