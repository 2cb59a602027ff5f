#!/usr/bin/env bash
# msdenoise against PCL's moving least squares on the issue's fandisk case
# (100 000 points, noise 0.5 % of the diagonal), both measured on this
# machine in the same minutes: ROUNDS rounds, each one whole PCL process
# then one whole msdenoise process (defaults), and the quality of both
# outputs against the ground-truth mesh (msdenoise-eval).
#
# This machine's speed changes from minute to minute; a ratio of runs taken
# side by side does not. Target: msdenoise at least 2x faster than PCL's MLS
# at better quality (p2m RMS, normal error and sharp RMS all lower).
# Prints every round; writes the ratios and the quality into its section of
# docs/benchmarks.md (BENCH_DOCS=0: not).
#
#   tools/compare_pcl.sh [ROUNDS] [--radius R]     (ROUNDS default 5; R default 0.03)
#
# PCL's MLS: polynomial order 2, radius R in unit-box lengths (0.03 gave
# the best p2m RMS of 0.02, 0.025, 0.03 and 0.035 on this case), its own
# kd-tree, 2 OpenMP threads; tools/pcl/pcl_mls.cpp. Needs g++ and PCL's
# headers and libraries (Debian/Ubuntu: `apt-get install libpcl-dev`);
# found through pkg-config (pcl_surface, eigen3).
set -euo pipefail
die() { echo "compare_pcl.sh: error: $*" >&2; exit 1; }
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=tools/common.sh
. "$root/tools/common.sh"
cmdline="$(command_line "$0" -- "$@")"
rounds=5
radius=0.03
while [[ $# -gt 0 ]]; do
    case "$1" in
        --radius) [[ $# -ge 2 ]] || die "--radius needs a value"; radius="$2"; shift 2 ;;
        -h|--help) sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0"; exit 0 ;;
        *[!0-9]*|"") die "unknown argument '$1' (usage: tools/compare_pcl.sh [ROUNDS] [--radius R])" ;;
        *) rounds="$1"; shift ;;
    esac
done
[[ "$rounds" -ge 1 ]] || die "ROUNDS must be at least 1"
# A plain decimal number (the pattern), not zero (python, the radius as an
# argument, not as code).
if ! [[ "$radius" =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]] \
    || ! python3 -c 'import sys; sys.exit(float(sys.argv[1]) <= 0)' "$radius"; then
    die "--radius must be a positive number, got '$radius'"
fi
cd "$root"
cargo build --release --workspace --quiet
target="$(target_dir "$root")"
bin="$target/release"
mls="$(build_pcl_mls "$root")" || die "no PCL MLS binary"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

# What the figures measure: a commit that changes none of it keeps the label.
code=(src tools/src tools/pcl Cargo.toml Cargo.lock)
conditions "$root" "${code[@]}"
fandisk_case "$root" "$bin" "$work"
python3 - "$bin" "$mls" "$work" "$rounds" "$radius" "$work/section.md" <<'PY'
import json, statistics, subprocess, sys, time
bin, mls, work, rounds, radius, section = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), sys.argv[5], sys.argv[6]
noisy = f"{work}/noisy.ply"
pcl = [mls, noisy, f"{work}/pcl.ply", radius, "2"]
ours = [f"{bin}/msdenoise", "denoise", noisy, "-o", f"{work}/ours.ply", "--quiet"]
def run(cmd):
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t
run(pcl); run(ours)  # warm the page cache
tp, to = [], []
for r in range(rounds):
    tp.append(run(pcl)); to.append(run(ours))
    print(f"   round {r + 1}: PCL MLS {tp[-1]:.3f} s, msdenoise {to[-1]:.3f} s, {tp[-1] / to[-1]:.2f}x")
def quality(out):
    e = json.loads(subprocess.run([f"{bin}/msdenoise-eval", "--mesh", f"{work}/gt.off", out, "--json"],
                                  check=True, capture_output=True, text=True).stdout)
    return e["p2m_rms"], e["normal_err_deg"], e["sharp_rms"]
qp, qo = quality(f"{work}/pcl.ply"), quality(f"{work}/ours.ply")
fmt = lambda q: f"p2m RMS {q[0]:.3f}, normal {q[1]:.2f} deg, sharp RMS {q[2]:.3f}"
mp, mo = statistics.median(tp), statistics.median(to)
ratios = [p / o for p, o in zip(tp, to)]
better = all(o < p for o, p in zip(qo, qp))
verdict = "met" if min(ratios) >= 2 and better else "NOT met"
print(f"PCL MLS (radius {radius}): median {mp:.3f} s ({min(tp):.3f}-{max(tp):.3f}); {fmt(qp)}")
print(f"msdenoise (defaults):  median {mo:.3f} s ({min(to):.3f}-{max(to):.3f}); {fmt(qo)}")
print(f"msdenoise is {mp / mo:.2f}x faster by the medians ({min(ratios):.2f}-{max(ratios):.2f}x round by round), "
      f"at {'better' if better else 'NOT better'} quality "
      f"(target >= 2x at better quality: {verdict})")
with open(section, "w") as f:
    f.write(f"""fandisk, 100 000 points, noise σ = 0.5 % of the diagonal, seed 1. PCL's moving least squares
(`tools/pcl/pcl_mls.cpp`: polynomial order 2, radius {radius} of the unit box, its own kd-tree, 2 threads) and
`msdenoise denoise` at its defaults, one whole process of each in turn, {rounds} round{'s' * (rounds != 1)}; quality from
`msdenoise-eval` (lengths in 1e-3 of the unit box).

| | p2m RMS | normal error (°) | sharp RMS | time, as a multiple of msdenoise's |
| --- | ---: | ---: | ---: | ---: |
| PCL MLS | {qp[0]:.3f} | {qp[1]:.2f} | {qp[2]:.3f} | {mp / mo:.2f}× ({min(ratios):.2f}–{max(ratios):.2f}× round by round) |
| msdenoise | {qo[0]:.3f} | {qo[1]:.2f} | {qo[2]:.3f} | 1× |

Target, msdenoise at least 2× faster in every round at better quality (all three figures
lower): {verdict}.
""")
PY
bench_section "$root" compare_pcl.sh "Against PCL's moving least squares" "$cmdline" "$work/section.md" \
    "$(revision "$root" "${code[@]}")"
