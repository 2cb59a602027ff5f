#!/usr/bin/env bash
# Measures the speed targets of the core denoiser on this machine and prints
# each figure beside its target:
#   1. fandisk, 100 000 points, noise 0.5 % of the diagonal, defaults: the
#      whole process (read, denoise, write), RUNS runs: min, median, max,
#      and the runs' CPU time (the same instructions every run, so a slower
#      CPU time is a slower machine).
#      Target: 0.5 s, and 2x faster than PCL's MLS (0.97 s), i.e. 0.485 s
#      (tools/compare_pcl.sh runs PCL beside it, in the same minutes).
#   2. criterion (`benches/pipeline.rs`): a whole pass at k = 12 on 100 000
#      and 1 000 000 points beside a bare kiddo k-NN pass over the same
#      points, in the same run. Targets: >= 1 M points/s (at both sizes),
#      and a whole pass in at most 2x the bare pass's time.
# This machine's speed varies from minute to minute: the ratio to the bare
# pass is the stable figure, the absolute ones hold for the minute they
# were taken in (the script prints the time). The ratios go into the
# script's section of docs/benchmarks.md (BENCH_DOCS=0: not).
#
#   tools/speed_targets.sh [RUNS] [--no-bench]      (RUNS default 8)
#
# About a minute once built; the first run also builds the bench profile.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=tools/common.sh
. "$root/tools/common.sh"
cmdline="$(command_line "$0" -- "$@")"
runs=8
bench=1
for a in "$@"; do
    case "$a" in
        --no-bench) bench=0 ;;
        *[!0-9]*|"") echo "usage: tools/speed_targets.sh [RUNS] [--no-bench]" >&2; exit 2 ;;
        *) runs="$a" ;;
    esac
done
cd "$root"
cargo build --release --workspace --quiet
target="$(target_dir "$root")"
bin="$target/release"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# CPU time the hypervisor took from this machine while measuring (Linux:
# the steal column of /proc/stat), printed at the end: a slow run with
# steal is the host's doing, not the code's.
stat_start="$(head -1 /proc/stat 2>/dev/null || true)"
steal() {
    python3 - "$stat_start" "$(head -1 /proc/stat 2>/dev/null || true)" <<'PY'
import sys
a, b = (s.split()[1:] for s in sys.argv[1:3])
if len(a) >= 8 and len(b) >= 8:
    d = [int(y) - int(x) for x, y in zip(a, b)]
    print(f"steal: {100 * d[7] / max(sum(d[:8]), 1):.1f} % of this machine's CPU time while measuring")
PY
}
# What the figures measure: a commit that changes none of it keeps the label.
code=(src benches Cargo.toml Cargo.lock)
conditions "$root" "${code[@]}"
fandisk_case "$root" "$bin" "$work"
section="$work/section.md"
python3 - "$bin/msdenoise" "$work" "$runs" "$section" <<'PY'
import os, resource, statistics, subprocess, sys, time
exe, work, runs, section = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
cmd = [exe, "denoise", f"{work}/noisy.ply", "-o", f"{work}/out.ply", "--quiet"]
subprocess.run(cmd, check=True)  # warm the page cache
def cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime
times, cpus = [], []
for _ in range(runs):
    t, c = time.perf_counter(), cpu()
    subprocess.run(cmd, check=True)
    times.append(time.perf_counter() - t)
    cpus.append(cpu() - c)
lo, med, hi = min(times), statistics.median(times), max(times)
verdict = "met" if hi <= 0.485 else ("met by the median" if med <= 0.485 else "NOT met")
print(f"fandisk 100 000 points, sigma 0.5 %, whole process, {runs} runs: "
      f"min {lo:.3f} s, median {med:.3f} s, max {hi:.3f} s "
      f"(target <= 0.5 s and <= 0.485 s: {verdict})")
# Every run executes the same instructions: its CPU time moves with the
# machine's speed, not the code's.
print(f"   CPU time (user + system) of a run: median {statistics.median(cpus):.3f} s, "
      f"{min(cpus):.3f}-{max(cpus):.3f} s")
with open(section, "w") as f:
    f.write(f"fandisk, 100 000 points, noise σ = 0.5 %, defaults, the whole process {runs} times: "
            f"it had {statistics.median(c / t for c, t in zip(cpus, times)):.2f} cores on average "
            f"(CPU time ÷ wall time, median; at most {os.cpu_count()}), and the slowest run took "
            f"{hi / lo:.2f}× the fastest. The absolute "
            "targets (fandisk in at most 0.5 s, a whole pass at 1 M points/s or more) are printed "
            "by the script for the minutes it runs in; they hold only for those minutes.\n")
PY

finish() {
    echo >>"$section"
    steal | tee -a "$section"
    bench_section "$root" speed_targets.sh "Speed targets: a whole pass against a bare k-NN pass" \
        "$cmdline" "$section" "$(revision "$root" "${code[@]}")"
}
[ "$bench" = 1 ] || { finish; exit 0; }
# The whole pass and the bare pass at k = 12 only (the other steps' benches
# are skipped; their set-up still runs).
touch "$work/bench.start"
if ! cargo bench --bench pipeline -- 'steps/[0-9]+/(whole_pass|knn_bare_kiddo)/12$' \
    >"$work/bench.log" 2>&1; then
    cat "$work/bench.log" >&2
    exit 1
fi
python3 - "$target/criterion" "$work/bench.start" "$section" <<'PY'
import json, os, sys
base, start, section = sys.argv[1], os.path.getmtime(sys.argv[2]), sys.argv[3]
def seconds(n, name):
    path = f"{base}/steps_{n}/{name}/12/new/estimates.json"
    if os.path.getmtime(path) < start:
        sys.exit(f"speed_targets.sh: {path} was not written by this run")
    with open(path) as f:
        e = json.load(f)["mean"]
    ci = e["confidence_interval"]
    return e["point_estimate"] / 1e9, ci["lower_bound"] / 1e9, ci["upper_bound"] / 1e9
rows = []
for n in (100_000, 1_000_000):
    w, wl, wu = seconds(n, "whole_pass")
    b, _, _ = seconds(n, "knn_bare_kiddo")
    rows.append(f"| {n:_} | {w / b:.2f}× | {'met' if w <= 2 * b else 'NOT met'} |".replace("_", " "))
    rate = n / w / 1e6
    line = (f"{n:>9} points, k = 12: whole pass {rate:.2f} M/s ({n / wu / 1e6:.2f}-{n / wl / 1e6:.2f}), "
            f"bare k-NN pass {n / b / 1e6:.2f} M/s, whole / bare {w / b:.2f}x (target <= 2x: "
            f"{'met' if w <= 2 * b else 'NOT met'}); target >= 1 M/s: "
            f"{'met' if rate >= 1.0 else 'NOT met'}")
    print(line)
with open(section, "a") as f:
    f.write("\nCriterion (`benches/pipeline.rs`, a noisy sphere in Morton order, 2 threads): a whole "
            "pass at k = 12 (the k-NN graph, steps 1–4, the segment labels) against a bare kiddo "
            "k-NN pass (tree build and one query per point) over the same points, in the same run.\n\n"
            "| points | whole pass ÷ bare k-NN pass | target ≤ 2× |\n| ---: | ---: | --- |\n"
            + "\n".join(rows) + "\n")
PY
finish
