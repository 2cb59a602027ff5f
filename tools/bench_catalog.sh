#!/usr/bin/env bash
# Catalog benchmark: a synthetic airborne LiDAR scene (msdenoise-lidar, 10 M
# points by default) cut into a 3×3 grid of tiles (msdenoise-tiles), then
# `msdenoise denoise tiles/* --out-dir DIR` against the same points as one
# file, both at the default memory budget, the runs alternating (file,
# catalog, file, catalog, …) under /usr/bin/time -v. Prints and writes into
# its section of docs/benchmarks.md (BENCH_DOCS=0: not):
# - the catalog's wall time over the single file's, round by round and the
#   median (a ratio of runs minutes apart on the same machine, never an
#   absolute time; goal ≤ 1.1×);
# - the peak anonymous RSS of both (the run's --report) and their maximum
#   RSS (/usr/bin/time -v, page cache included) against the budget;
# - whether the catalog's outputs are, record for record, the single file's
#   output cut the way its input was (msdenoise-tiles --assign-by).
#
# Usage: tools/bench_catalog.sh [WORKDIR] [POINTS]   (default: /tmp/msdenoise-bench-catalog 10000000)
# Env:   ROUNDS=2 (pairs of runs)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/tools/common.sh"
cmdline="$(command_line "$0" ROUNDS -- "$@")"
work="${1:-/tmp/msdenoise-bench-catalog}"
points="${2:-10000000}"
rounds="${ROUNDS:-2}"
mkdir -p "$work"
cargo build --release -q --manifest-path "$here/Cargo.toml" --bin msdenoise
cargo build --release -q --manifest-path "$here/Cargo.toml" -p msdenoise-tools \
  --bin msdenoise-lidar --bin msdenoise-tiles
# The commit of the binaries just built (a run may span commits).
rev="$(revision "$here" src tools/src Cargo.toml Cargo.lock)"
bin="$(target_dir "$here")/release"

field() { python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
# The wall time /usr/bin/time -v measured, in seconds ("h:mm:ss" or "m:ss.ss").
wall() {
  awk -F': ' '/Elapsed \(wall clock\)/ {n = split($2, p, ":"); s = 0
    for (i = 1; i <= n; i++) s = s * 60 + p[i]; print s}' "$1"
}
max_rss_mib() { awk '/Maximum resident/ {printf "%.0f", $6 / 1024}' "$1"; }

scene="$work/scene-$points.las"
[ -s "$scene" ] || "$bin/msdenoise-lidar" --points "$points" -o "$scene" >/dev/null
tiles="$work/tiles-$points"
if [ ! -s "$tiles/tile_r2_c2.las" ]; then
  rm -rf "$tiles"
  "$bin/msdenoise-tiles" "$scene" --grid 3x3 --check -o "$tiles" >&2
fi

ratios=()
for r in $(seq "$rounds"); do
  rm -rf "$work/single.las" "$work/catalog"
  /usr/bin/time -v "$bin/msdenoise" denoise "$scene" -o "$work/single.las" -q \
    --report "$work/single-$r.json" 2>"$work/time-single-$r.txt"
  /usr/bin/time -v "$bin/msdenoise" denoise "$tiles"/*.las --out-dir "$work/catalog" -q \
    --report "$work/catalog-$r.json" 2>"$work/time-catalog-$r.txt"
  ts="$(wall "$work/time-single-$r.txt")"; tc="$(wall "$work/time-catalog-$r.txt")"
  ratios+=("$(python3 -c "print(f'{$tc / $ts:.2f}')")")
  echo "round $r: catalog ÷ single file = ${ratios[-1]}×" >&2
done
median="$(python3 -c 'import statistics, sys; print(f"{statistics.median(map(float, sys.argv[1:])):.2f}")' "${ratios[@]}")"

# The single file's output cut as its input was, against the catalog's.
rm -rf "$work/single-cut"
"$bin/msdenoise-tiles" "$work/single.las" --grid 3x3 --assign-by "$scene" -o "$work/single-cut" >/dev/null
same="$(python3 - "$work/catalog" "$work/single-cut" <<'PY'
import os, struct, sys
def records(path):
    b = open(path, "rb").read()
    offset, = struct.unpack_from("<I", b, 96)
    length, = struct.unpack_from("<H", b, 105)
    n, = struct.unpack_from("<Q", b, 247)
    return b[offset:offset + n * length], length, n
names = sorted(os.listdir(sys.argv[2]))
total = differ = other = steps = 0
for name in names:
    (a, la, na), (b, lb, nb) = records(os.path.join(sys.argv[1], name)), records(os.path.join(sys.argv[2], name))
    assert (la, na) == (lb, nb), name
    total += na
    if a == b:
        continue
    for k in range(na):
        ra, rb = a[k * la:(k + 1) * la], b[k * la:(k + 1) * la]
        if ra != rb:
            differ += 1
            other += ra[12:] != rb[12:]
            xa, xb = struct.unpack_from("<3i", ra), struct.unpack_from("<3i", rb)
            steps = max(steps, *(abs(p - q) for p, q in zip(xa, xb)))
count = lambda v: f"{v:,}".replace(",", " ")
if differ == 0:
    print(f"identical, every point record of the {len(names)} tiles ({count(total)} points)")
else:
    print(f"DIFFERENT: {count(differ)} of {count(total)} point records differ, by at most {steps} "
          f"step(s) of the scale in X, Y or Z; {other} of them in another field too")
PY
)"

# Memory: the largest of the rounds.
peak() { # PREFIX EXPR-over-a-report
  python3 - "$work" "$rounds" "$1" "$2" <<'PY'
import json, sys
work, rounds, prefix, expr = sys.argv[1], int(sys.argv[2]), sys.argv[3], sys.argv[4]
rs = [json.load(open(f"{work}/{prefix}-{i}.json")) for i in range(1, rounds + 1)]
print(round(max(eval(expr) for r in rs) / 2**20))
PY
}
max_rss() { # PREFIX
  for i in $(seq "$rounds"); do max_rss_mib "$work/time-$1-$i.txt"; echo; done | sort -n | tail -1
}
budget_mib="$(field "$work/single-1.json" "r['memory_budget_bytes'] // 2**20")"
anon_single="$(peak single "r['memory']['peak_rss_anon_bytes']")"
anon_catalog="$(peak catalog "max(f['memory']['peak_rss_anon_bytes'] for f in r['files'])")"
engine_single="$(field "$work/single-1.json" "r['engine']")"
met() { python3 -c "print('met' if $1 else 'not met')"; }
{
  echo "A synthetic airborne scene of $(printf "%'d" "$points" | tr , ' ') points (\`msdenoise-lidar\`, LAS 1.4 point format 6)" \
    "cut into 3×3 tiles by \`msdenoise-tiles --grid 3x3\`: \`msdenoise denoise tiles/*.las --out-dir\`" \
    "against \`msdenoise denoise scene.las -o\` on the same points, both at the default budget" \
    "($budget_mib MiB; the single file ran $engine_single). $rounds rounds, each the file then the" \
    "catalog, under \`/usr/bin/time -v\`: the time is the ratio of the two runs of a round (wall clock," \
    "whole process), never an absolute figure. Peak anonymous RSS is the program's own memory" \
    "(its \`--report\`); maximum RSS (\`time -v\`) adds the page cache of mapped files; both the" \
    "largest of the rounds."
  echo
  echo "| figure | single file | catalog | goal | |"
  echo "| --- | ---: | ---: | --- | --- |"
  echo "| wall time, catalog ÷ single file | 1 | ${median}× (rounds: $(printf '%s× ' "${ratios[@]}" | sed 's/ $//')) | ≤ 1.1× | $(met "$median <= 1.1") |"
  echo "| peak anonymous RSS | $anon_single MiB | $anon_catalog MiB | ≤ $budget_mib MiB | $(met "max($anon_single, $anon_catalog) <= $budget_mib") |"
  echo "| maximum RSS (\`time -v\`) | $(max_rss single) MiB | $(max_rss catalog) MiB | — | |"
  echo
  echo "Outputs: the catalog's against the single file's output cut as its input was" \
    "(\`msdenoise-tiles --assign-by\`): $same."
} >"$work/section.md"
cat "$work/section.md"
bench_section "$here" bench_catalog.sh "Catalogs: 3×3 tiles against one file" "$cmdline" \
  "$work/section.md" "$rev"
rm -f "$work/section.md"
