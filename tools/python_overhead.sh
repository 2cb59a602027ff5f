#!/usr/bin/env bash
# The Python package's cost over the Rust library: `msdenoise.denoise(xyz)`
# on the speed targets' fandisk case (100 000 points, noise 0.5 %) against
# the library's array entry (`job::points::denoise_points`, timed in a Rust
# process by msdenoise-arraybench) on the same points, in alternating
# blocks of the same run (each block a fresh process: one warm-up call,
# then RUNS timed calls). Goal: at most 5 % over the library. The ratio of
# the medians (the machine's speed cancels out of it; the absolute times do
# not, and are not kept) goes into the script's section of
# docs/benchmarks.md (BENCH_DOCS=0: not).
#
#   tools/python_overhead.sh [ROUNDS] [RUNS]        (defaults 4 and 3)
#
# MSDENOISE_PYTHON: a Python with the package installed; by default a
# throwaway venv gets `pip install ./python numpy` (a few minutes).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=tools/common.sh
. "$root/tools/common.sh"
cmdline="$(command_line "$0" MSDENOISE_PYTHON -- "$@")"
rounds="${1:-4}"
runs="${2:-3}"
[[ "$rounds$runs" =~ ^[0-9]+$ ]] || { echo "usage: tools/python_overhead.sh [ROUNDS] [RUNS]" >&2; exit 2; }
cargo build --release --quiet --manifest-path "$root/Cargo.toml" -p msdenoise-tools \
    --bin msdenoise-gen --bin msdenoise-arraybench
bin="$(target_dir "$root")/release"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python="${MSDENOISE_PYTHON:-}"
if [[ -z "$python" ]]; then
    python3 -m venv "$work/venv"
    "$work/venv/bin/python" -m pip install --quiet "$root/python" numpy
    python="$work/venv/bin/python"
fi
code=(src python/src python/msdenoise Cargo.toml Cargo.lock)
conditions "$root" "${code[@]}"
fandisk_case "$root" "$bin" "$work"

# The Python side: the PLY's x, y, z as the (n, 3) float64 array a user
# would hand over, then RUNS timed calls after a warm-up.
cat >"$work/py_side.py" <<'PY'
import sys, time
import numpy as np
import msdenoise
path, runs = sys.argv[1], int(sys.argv[2])
data = open(path, "rb").read()
end = data.index(b"end_header\n") + len(b"end_header\n")
header = data[:end].decode().splitlines()
types = {"double": "<f8", "float": "<f4", "uchar": "u1", "uint": "<u4", "int": "<i4", "ushort": "<u2"}
dtype = [(l.split()[2], types[l.split()[1]]) for l in header if l.startswith("property")]
count = next(int(l.split()[2]) for l in header if l.startswith("element vertex"))
v = np.frombuffer(data, dtype=dtype, count=count, offset=end)
xyz = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)
msdenoise.denoise(xyz)
for _ in range(runs):
    t = time.perf_counter()
    out = msdenoise.denoise(xyz)
    print(time.perf_counter() - t)
    del out
PY

: >"$work/rust.txt"
: >"$work/python.txt"
for ((r = 0; r < rounds; r++)); do
    "$bin/msdenoise-arraybench" "$work/noisy.ply" "$runs" >>"$work/rust.txt"
    "$python" "$work/py_side.py" "$work/noisy.ply" "$runs" >>"$work/python.txt"
done
section="$work/section.md"
python3 - "$work/rust.txt" "$work/python.txt" "$section" "$rounds" "$runs" <<'PY'
import statistics, sys
rust, py = ([float(l) for l in open(p)] for p in sys.argv[1:3])
section, rounds, runs = sys.argv[3], int(sys.argv[4]), int(sys.argv[5])
ratio = statistics.median(py) / statistics.median(rust)
best = min(py) / min(rust)
# Round by round (each round's Python block beside its Rust block): how far
# the machine's drift moves the ratio.
by_round = [statistics.median(py[r * runs:(r + 1) * runs]) / statistics.median(rust[r * runs:(r + 1) * runs])
            for r in range(rounds)]
spread = f"{min(by_round):.2f}–{max(by_round):.2f}×"
verdict = "met" if ratio <= 1.05 else "NOT met"
print(f"msdenoise.denoise / job::points::denoise_points, fandisk 100 000 points, "
      f"{rounds} rounds of {runs} calls a side: median {ratio:.3f}x, fastest {best:.3f}x, "
      f"round by round {spread} (goal <= 1.05x: {verdict})")
with open(section, "w") as f:
    f.write("`msdenoise.denoise(xyz)` from Python (an (n, 3) float64 array in, the denoised array "
            "and the report dict out) against the library's array entry "
            "`job::points::denoise_points` in a Rust process, on the same 100 000 fandisk points "
            f"(noise σ = 0.5 %, defaults), in {rounds} alternating rounds of {runs} calls a side "
            "after a warm-up.\n\n"
            "| Python ÷ Rust | median | fastest | round by round | goal ≤ 1.05× |\n"
            "| --- | ---: | ---: | ---: | --- |\n"
            f"| msdenoise.denoise | {ratio:.3f}× | {best:.3f}× | {spread} | {verdict} |\n")
PY
bench_section "$root" python_overhead.sh "Python package: the array call against the Rust library" \
    "$cmdline" "$section" "$(revision "$root" "${code[@]}")"
