#!/usr/bin/env bash
# Runs each fuzz target of tools/fuzz (cargo-fuzz / libFuzzer) for a bounded
# time and prints the executions and crashes per target.
#
#   tools/fuzz.sh [SECONDS]        # SECONDS per target, default 60
#
# Environment:
#   TARGETS="ply xyz las core"     targets to run (default: all four)
#   SANITIZER=none                 cargo-fuzz sanitizer (none, address, ...);
#                                  the code under test is safe Rust, so none
#                                  (about twice the executions) is the default
#   JOBS=1                         libFuzzer fork-mode jobs per target
#   MAX_LEN=4096                   largest input libFuzzer generates
#
# libFuzzer runs in fork mode with -ignore_crashes, so one run can find more
# than one crash. The corpus grows in tools/fuzz/corpus/TARGET (seeded from
# tools/fuzz/seeds/TARGET, which `cargo run --example make_seeds` writes);
# crash, timeout and out-of-memory inputs go to tools/fuzz/artifacts/TARGET.
# Turn each into a regression test: copy it to
# tests/fixtures/regressions/TARGET-NAME.EXT (EXT: ply, xyz, las, laz or bin
# for core) and `cargo test --test integration fuzz_regressions` replays it.
#
# cargo-fuzz needs the nightly-only -Z flags; on a stable toolchain they are
# enabled with RUSTC_BOOTSTRAP=1, which this script sets.
set -euo pipefail

secs=${1:-60}
case $secs in '' | *[!0-9]*) echo "usage: $0 [SECONDS]" >&2; exit 2 ;; esac
targets=${TARGETS:-ply xyz las core}
sanitizer=${SANITIZER:-none}
jobs=${JOBS:-1}
max_len=${MAX_LEN:-4096}

fuzz_dir=$(cd "$(dirname "$0")/fuzz" && pwd)
cd "$fuzz_dir"

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "fuzz.sh: installing cargo-fuzz from crates.io" >&2
    cargo install cargo-fuzz --locked
fi
if ! rustc --version | grep -q nightly; then
    export RUSTC_BOOTSTRAP=1
fi
# One thread per fuzzing process: the core's results do not depend on it and
# the machine has few cores.
export RAYON_NUM_THREADS=1

if [ ! -d seeds ]; then
    cargo run --quiet --release --example make_seeds -- seeds
fi

echo "fuzz.sh: building the targets (sanitizer: $sanitizer)" >&2
cargo fuzz build --sanitizer "$sanitizer" >build.log 2>&1 || {
    cat build.log >&2
    exit 1
}
rm -f build.log

summary=()
total_crashes=0
for t in $targets; do
    mkdir -p "corpus/$t" "artifacts/$t"
    work=$(mktemp -d)
    find "artifacts/$t" -type f | sort >"$work/before"
    log="$work/log"
    echo "fuzz.sh: $t for ${secs}s" >&2
    # TMPDIR: the readers' input files go to a directory removed afterwards.
    TMPDIR="$work" cargo fuzz run --sanitizer "$sanitizer" "$t" "corpus/$t" "seeds/$t" -- \
        -max_total_time="$secs" -max_len="$max_len" -timeout=20 -rss_limit_mb=4096 \
        -fork="$jobs" -ignore_crashes=1 -ignore_timeouts=1 -ignore_ooms=1 \
        -print_final_stats=1 -close_fd_mask=1 >"$log" 2>&1 || true
    # Fork mode reports "#EXECS: cov: ..." lines; the last is the total.
    execs=$(grep -oE '^#[0-9]+' "$log" | tail -1 | tr -d '#')
    if [ -z "$execs" ]; then
        execs=$(grep -oE 'stat::number_of_executed_units: [0-9]+' "$log" | grep -oE '[0-9]+$' | tail -1)
    fi
    find "artifacts/$t" -type f | sort >"$work/after"
    comm -13 "$work/before" "$work/after" >"$work/new"
    crashes=$(wc -l <"$work/new")
    total_crashes=$((total_crashes + crashes))
    corpus=$(find "corpus/$t" -type f | wc -l)
    cp "$log" "artifacts/$t.log"
    summary+=("$(printf '%-5s executions %10s  crashes %3d  corpus %5d' "$t" "${execs:-?}" "$crashes" "$corpus")")
    # The first few new inputs (all are in artifacts/TARGET).
    while read -r f; do
        summary+=("      tools/fuzz/$f")
    done < <(head -n 5 "$work/new")
    if [ "$crashes" -gt 5 ]; then
        summary+=("      ... and $((crashes - 5)) more in tools/fuzz/artifacts/$t/")
    fi
    rm -rf "$work"
done

echo "fuzz.sh: ${secs}s per target (logs: tools/fuzz/artifacts/TARGET.log)"
printf '%s\n' "${summary[@]}"
[ "$total_crashes" -eq 0 ]
