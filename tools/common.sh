# shellcheck shell=bash
# Helpers the tools/ scripts share; sourced, not run.

# The workspace's target directory (CARGO_TARGET_DIR and config included),
# from cargo itself. $1: the repository root.
target_dir() {
    cargo metadata --format-version 1 --no-deps --manifest-path "$1/Cargo.toml" \
        | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])'
}

# HEAD's short hash, with "+uncommitted changes" when any of the given
# paths differ from it; "unknown" outside a git checkout.
# $1: the repository root; the rest: paths that make a measurement's code.
revision() {
    local root="$1" rev
    shift
    rev="$(git -C "$root" rev-parse --short HEAD 2>/dev/null)" || { echo unknown; return; }
    if ! git -C "$root" diff --quiet HEAD -- "$@" 2>/dev/null; then
        rev="$rev+uncommitted changes"
    fi
    echo "$rev"
}
