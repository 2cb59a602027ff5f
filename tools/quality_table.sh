#!/usr/bin/env bash
# The quality table: noisy fandisk clouds (msdenoise-gen), denoised by each
# `msdenoise denoise --method`, measured against the ground-truth mesh
# (msdenoise-eval). Prints a Markdown table on stdout and writes it into its
# section of docs/benchmarks.md (BENCH_DOCS=0: stdout only); progress goes to
# stderr. Times are ratios to meanshift's, the methods' runs alternating.
#
# Usage: tools/quality_table.sh [OPTIONS] [-- DENOISE_OPTIONS...]
#
#   --noise "0.002 0.005 0.01"   noise levels, fractions of the bbox diagonal  (env NOISES)
#   --methods "meanshift trilateral bilateral laplacian"                      (env METHODS)
#   --runs N        timed runs per cell, the best is reported (default 3)      (env RUNS)
#   --points N      points per cloud (default 100000)                          (env POINTS)
#   --seed S        generator seed (default 1)                                 (env SEED)
#   --mesh FILE.off model (default tools/data/fandisk.off)                     (env MESH)
#   --keep DIR      keep the clouds, reports and eval JSON in DIR instead of a
#                   temporary directory removed at the end
#   --no-build      skip `cargo build --release --workspace`
#   -h, --help
#
# Everything after `--` is passed to every `msdenoise denoise` call, e.g.
#   tools/quality_table.sh -- --k 32
#   METHODS=meanshift NOISES=0.005 tools/quality_table.sh -- --iterations 5
set -euo pipefail

die() { echo "quality_table.sh: error: $*" >&2; exit 1; }
usage() { sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0"; }

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/common.sh"
cmdline="$(command_line "$0" NOISES METHODS RUNS POINTS SEED MESH -- "$@")"

noises="${NOISES:-0.002 0.005 0.01}"
methods="${METHODS:-meanshift trilateral bilateral laplacian}"
runs="${RUNS:-3}"
points="${POINTS:-100000}"
seed="${SEED:-1}"
mesh="${MESH:-$here/data/fandisk.off}"
keep=""
build=1
extra=()

need_arg() { [[ $# -ge 2 && -n "$2" ]] || die "option $1 needs a value"; }
while [[ $# -gt 0 ]]; do
    case "$1" in
        --noise|--noises) need_arg "$@"; noises="$2"; shift 2 ;;
        --methods|--method) need_arg "$@"; methods="$2"; shift 2 ;;
        --runs) need_arg "$@"; runs="$2"; shift 2 ;;
        --points) need_arg "$@"; points="$2"; shift 2 ;;
        --seed) need_arg "$@"; seed="$2"; shift 2 ;;
        --mesh) need_arg "$@"; mesh="$2"; shift 2 ;;
        --keep) need_arg "$@"; keep="$2"; shift 2 ;;
        --no-build) build=0; shift ;;
        -h|--help) usage; exit 0 ;;
        --) shift; extra=("$@"); break ;;
        *) die "unknown option '$1' (denoiser options go after '--'; see --help)" ;;
    esac
done

# Commas are accepted as separators too.
read -r -a noise_list <<<"${noises//,/ }"
read -r -a method_list <<<"${methods//,/ }"
[[ ${#noise_list[@]} -gt 0 ]] || die "no noise levels given"
[[ ${#method_list[@]} -gt 0 ]] || die "no methods given"
for nz in "${noise_list[@]}"; do
    [[ "$nz" =~ ^([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?$ ]] || die "bad noise level '$nz'"
done
[[ "$runs" =~ ^[1-9][0-9]*$ ]] || die "--runs must be a positive integer, got '$runs'"
[[ "$points" =~ ^[1-9][0-9]*$ ]] || die "--points must be a positive integer, got '$points'"
[[ "$seed" =~ ^[0-9]+$ ]] || die "--seed must be a non-negative integer, got '$seed'"
[[ -f "$mesh" ]] || die "mesh '$mesh' not found"
mesh="$(cd "$(dirname "$mesh")" && pwd)/$(basename "$mesh")"
command -v python3 >/dev/null || die "python3 is required (JSON parsing, table)"
command -v cargo >/dev/null || die "cargo is required"

# ---- build -------------------------------------------------------------------
if [[ $build -eq 1 ]]; then
    echo "building: cargo build --release --workspace" >&2
    cargo build --release --workspace --manifest-path "$root/Cargo.toml" >&2 \
        || die "cargo build --release --workspace failed"
fi
target="$(target_dir "$root")" || die "cargo metadata failed"
bin="$target/release"
denoise="$bin/msdenoise"
gen="$bin/msdenoise-gen"
evalb="$bin/msdenoise-eval"
for b in "$denoise" "$gen" "$evalb"; do
    [[ -x "$b" ]] || die "binary $b missing (build with cargo build --release --workspace)"
done

# ---- work dir ----------------------------------------------------------------
if [[ -n "$keep" ]]; then
    mkdir -p "$keep" || die "cannot create '$keep'"
    work="$(cd "$keep" && pwd)"
else
    work="$(mktemp -d "${TMPDIR:-/tmp}/quality_table.XXXXXX")" || die "mktemp failed"
    trap 'rm -rf -- "$work"' EXIT
    trap 'exit 130' INT
    trap 'exit 143' TERM
fi
echo "work dir: $work${keep:+ (kept)}" >&2
# Private copies: a concurrent `cargo build` cannot swap a binary mid-table.
mkdir -p "$work/bin"
cp "$denoise" "$gen" "$evalb" "$work/bin/" || die "cannot copy the binaries to $work/bin"
denoise="$work/bin/msdenoise"; gen="$work/bin/msdenoise-gen"; evalb="$work/bin/msdenoise-eval"
results="$work/results.jsonl"
: >"$results"

# Appends one JSON line to results.jsonl (python: no jq dependency).
record() { # kind noise method seconds eval.json [report.json]
    python3 - "$@" >>"$results" <<'PY' || die "cannot parse the JSON of $2 $3 ($5 ${6:-})"
import json, sys
kind, noise, method, secs, ev = sys.argv[1:6]
rep = sys.argv[6] if len(sys.argv) > 6 else None
row = {"kind": kind, "noise": noise, "method": method,
       "seconds": float(secs) if secs else None, "eval": json.load(open(ev))}
if rep:
    s = json.load(open(rep))["settings"]
    row["k"], row["iterations"] = s["k"], s["iterations"]
print(json.dumps(row))
PY
}

now() { echo "${EPOCHREALTIME/,/.}"; }

t_start=$(now)
declare -A best
for nz in "${noise_list[@]}"; do
    noisy="$work/noisy_$nz.ply"
    gt="$work/gt_$nz.off"
    echo "== noise $nz: msdenoise-gen" >&2
    "$gen" --mesh "$mesh" --points "$points" --noise "$nz" --seed "$seed" \
        -o "$noisy" --mesh-out "$gt" 2>"$work/gen_$nz.log" \
        || { cat "$work/gen_$nz.log" >&2; die "msdenoise-gen failed at noise $nz"; }
    "$evalb" --mesh "$gt" "$noisy" --json >"$work/eval_input_$nz.json" \
        || die "msdenoise-eval failed on the noisy input at noise $nz"
    record input "$nz" input "" "$work/eval_input_$nz.json"

    # Rounds of one run of every method, so that the methods' times are
    # taken in the same minutes and their ratios mean something on a
    # machine whose speed drifts.
    best=()
    for ((r = 1; r <= runs; r++)); do
        for m in "${method_list[@]}"; do
            out="$work/out_${nz}_$m.ply"
            rep="$work/report_${nz}_$m.json"
            o="$out"; rp="$rep"
            [[ $r -gt 1 ]] && { o="$work/rerun.ply"; rp="$work/rerun.json"; }
            cmd=("$denoise" denoise "$noisy" -o "$o" --method "$m" --quiet --report "$rp" ${extra[@]+"${extra[@]}"})
            t0=$(now)
            "${cmd[@]}" 2>"$work/denoise.log" \
                || { cat "$work/denoise.log" >&2; die "msdenoise denoise failed (noise $nz, method $m): ${cmd[*]}"; }
            t1=$(now)
            t=$(python3 -c "print(f'{$t1 - $t0:.3f}')")
            best[$m]=$(python3 -c "print(min(float(x) for x in '${best[$m]:-} $t'.split()))")
            if [[ $r -gt 1 ]] && ! cmp -s "$out" "$o"; then
                echo "   warning: run $r of $m at noise $nz wrote a different cloud than run 1 (non-deterministic?)" >&2
            fi
            echo "   $m run $r/$runs: ${t} s" >&2
        done
    done
    rm -f "$work/rerun.ply" "$work/rerun.json"
    for m in "${method_list[@]}"; do
        out="$work/out_${nz}_$m.ply"
        "$evalb" --mesh "$gt" "$out" --json >"$work/eval_${nz}_$m.json" \
            || die "msdenoise-eval failed on $out"
        record denoised "$nz" "$m" "${best[$m]}" "$work/eval_${nz}_$m.json" "$work/report_${nz}_$m.json"
        [[ -n "$keep" ]] || rm -f "$out"  # 100k-point clouds add up
    done
done
t_end=$(now)

# ---- table -------------------------------------------------------------------
rev="$(revision "$root" src tools/src tools/data Cargo.toml Cargo.lock)"
python3 - "$results" "$(basename "$mesh" .off)" "$points" "$seed" "$runs" \
    "${extra[*]+${extra[*]}}" >"$work/table.md" <<'PY'
import json, sys
path, model, points, seed, runs, extra = sys.argv[1:7]
rows = [json.loads(l) for l in open(path)]

def f(x, nd):
    return "—" if x is None else f"{x:.{nd}f}"

def pct(noise):
    s = f"{float(noise) * 100:.4f}".rstrip("0").rstrip(".")
    return s

# Times as ratios to one method's at the same noise (meanshift's, or the
# first method's when meanshift was not run): runs of the methods alternate,
# so the ratio holds when the machine's speed drifts, the seconds do not.
base = {}
for r in rows:
    if r["kind"] == "denoised" and (r["noise"] not in base or r["method"] == "meanshift"):
        base[r["noise"]] = (r["method"], r["seconds"])
unit = "meanshift" if all(m == "meanshift" for m, _ in base.values()) else "the first method"

opts = f"`{extra}`" if extra else "defaults"
print(f"{model}, {int(points):_} points, seed {seed}; `msdenoise denoise` options: {opts}; ".replace("_", " ")
      + f"noise σ in % of the bounding-box diagonal; lengths in 1e-3 of the unit box; "
      + f"time = whole process (read, denoise, write), best of {runs} alternating runs, "
      + f"as a multiple of {unit}'s at the same noise.")
print()
print("| noise σ (%) | method | p2m RMS | normal error (°) | sharp RMS | drift L2 | drift L∞ | k | iterations | time |")
print("| ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
for r in rows:
    e = r["eval"]
    if r["kind"] == "input":
        cells = [pct(r["noise"]), "*noisy input*", f(e["input_p2m_rms"], 3),
                 f(e["input_normal_err_deg"], 2), f(e.get("input_sharp_rms"), 3),
                 "—", "—", "—", "—", "—"]
    else:
        cells = [pct(r["noise"]), r["method"], f(e["p2m_rms"], 3), f(e["normal_err_deg"], 2),
                 f(e.get("sharp_rms"), 3), f(e["drift_l2"], 3), f(e["drift_linf"], 3),
                 str(r["k"]), str(r["iterations"]), f"{r['seconds'] / base[r['noise']][1]:.2f}×"]
    print("| " + " | ".join(cells) + " |")
PY
cat "$work/table.md"
bench_section "$root" quality_table.sh "Quality: $(basename "$mesh" .off) against its mesh" \
    "$cmdline" "$work/table.md" "$rev"
python3 -c "print(f'total: {$t_end - $t_start:.1f} s (after the build)')" >&2
