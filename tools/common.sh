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

# One line on the measurement's conditions: UTC time, the commit (as
# `revision`), cores and load. $1: the repository root; the rest: as for
# `revision`.
conditions() {
    local root="$1"
    shift
    echo "$(date -u '+%Y-%m-%d %H:%M:%S UTC'), commit $(revision "$root" "$@"), $(nproc 2>/dev/null || echo '?') cores, load $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?')"
}

# The speed targets' case: fandisk, 100 000 points, noise 0.5 % of the
# diagonal, seed 1, written to $3/noisy.ply (and the ground-truth mesh to
# $3/gt.off). $1: the repository root; $2: the release binaries' directory.
fandisk_case() {
    "$2/msdenoise-gen" --mesh "$1/tools/data/fandisk.off" --points 100000 --noise 0.005 --seed 1 \
        -o "$3/noisy.ply" --mesh-out "$3/gt.off" 2>/dev/null
}
