#!/usr/bin/env bash
# Issue #3's LAZ figure: the LAZ reading and writing done by
# `msdenoise denoise in.laz -o out.laz --out-of-core` against the time the
# las crate alone needs to decode the same file and encode its points again
# (tools/src/bin/msdenoise-lazbench.rs).
#
#   tools/laz_io.sh [DIR] [POINTS]     (defaults: /tmp/msdenoise-laz-io, 1000000)
#
# Definition. msdenoise's LAZ I/O = the report's seconds.read (the one
# validated decode of the input, its positions and raw records written to
# the temp directory) + seconds.write (the streamed output pass: the cached
# records read back, X, Y, Z replaced, encoded by the las crate's writer,
# synced and renamed into place). The denoising in between is not I/O and
# is not counted. The baseline is the bare decode + re-encode with the
# crate's defaults (parallel decoder and encoder), synced like msdenoise's
# output; the unsynced and sequential baselines are printed too. RUNS
# rounds (default 3), each one run of every baseline and of msdenoise in
# turn; the best of each. Ratio = msdenoise LAZ I/O / baseline. The ratios
# go into the script's section of docs/benchmarks.md (BENCH_DOCS=0: not).
set -euo pipefail
# shellcheck source=tools/common.sh
. "$(dirname "$0")/common.sh"
CMDLINE="$(command_line "$0" RUNS -- "$@")"
DIR=${1:-/tmp/msdenoise-laz-io}
POINTS=${2:-1000000}
RUNS=${RUNS:-3}
cd "$(dirname "$0")/.."
cargo build --release -q -p msdenoise -p msdenoise-tools --bins
T=target/release
mkdir -p "$DIR"
IN="$DIR/scene-$POINTS.laz"
[ -f "$IN" ] || "$T/msdenoise-lidar" --points "$POINTS" -o "$IN"
echo "input: $IN ($(stat -c %s "$IN") bytes, $POINTS points); load: $(uptime | sed 's/.*load average: //')"

lesser() { # the smaller of two numbers, the second possibly empty
  python3 -c 'import sys; a, b = sys.argv[1:3]; print(min(float(a), float(b)) if b else a)' "$1" "$2"
}
bare() { # one bare decode + encode with the given options: its seconds
  "$T/msdenoise-lazbench" "$IN" -o "$DIR/bare.laz" "$@" \
    | python3 -c 'import json,sys; j=json.load(sys.stdin); print(j["seconds_decode"]+j["seconds_encode"]+j["seconds_open"])'
}
# Rounds of one run of each, so that the ratios compare runs taken in the
# same minutes; the best of each over the rounds.
BARE_SYNC=""; BARE=""; BARE_SEQ=""; IO=""
for _ in $(seq "$RUNS"); do
  BARE_SYNC=$(lesser "$(bare --sync)" "$BARE_SYNC")
  BARE=$(lesser "$(bare)" "$BARE")
  BARE_SEQ=$(lesser "$(bare --sequential)" "$BARE_SEQ")
  "$T/msdenoise" denoise "$IN" -o "$DIR/out.laz" --out-of-core -q --tmp-dir "$DIR" --report "$DIR/r.json"
  IO=$(lesser "$(python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(r["seconds"]["read"]+r["seconds"]["write"])' "$DIR/r.json")" "$IO")
done
python3 - "$DIR/r.json" "$IO" "$BARE_SYNC" "$BARE" "$BARE_SEQ" "$DIR/section.md" "$POINTS" "$(stat -c %s "$IN")" "$RUNS" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
io, bs, b, bq = map(float, sys.argv[2:6])
section, points, size, runs = sys.argv[6], int(sys.argv[7]), int(sys.argv[8]), sys.argv[9]
print(f"last msdenoise run: read {r['seconds']['read']:.2f} s, write {r['seconds']['write']:.2f} s "
      f"(written by: {r['output_written_by']}), wall {r['seconds']['wall']:.1f} s")
print(f"msdenoise LAZ I/O (best read + write): {io:.2f} s")
print(f"las crate bare decode + encode, parallel, synced:   {bs:.2f} s  -> ratio {io / bs:.2f}")
print(f"las crate bare decode + encode, parallel, unsynced: {b:.2f} s  -> ratio {io / b:.2f}")
print(f"las crate bare decode + encode, sequential:         {bq:.2f} s  -> ratio {io / bq:.2f}")
count = f"{points:,}".replace(",", " ")
with open(section, "w") as f:
    f.write(f"""A {count}-point synthetic airborne scene (`msdenoise-lidar`, LAS 1.4 point format 6) as LAZ,
{size / 1e6:.1f} MB. msdenoise's LAZ I/O is what `msdenoise denoise in.laz -o out.laz --out-of-core`
spends reading (one validated decode of the input, its positions and records cached in the temp
directory) and writing (the streamed re-encode of the output, synced and renamed); the denoising
in between is not counted. The baseline is the `las` crate alone decoding the same file and
encoding its points again (`msdenoise-lazbench`). Best of {runs} round{'s' * (runs != '1')}, each one run of
each in turn.

| baseline: the `las` crate's decode + encode | msdenoise's LAZ I/O ÷ baseline |
| --- | ---: |
| parallel decoder and encoder, output synced (as msdenoise's) | {io / bs:.2f}× |
| parallel, not synced | {io / b:.2f}× |
| sequential | {io / bq:.2f}× |
""")
PY
rm -f "$DIR/bare.laz" "$DIR/out.laz"
bench_section "$(pwd)" laz_io.sh "LAZ in and out against the las crate" "$CMDLINE" "$DIR/section.md" \
  "$(revision "$(pwd)" src tools/src Cargo.toml Cargo.lock)"
rm -f "$DIR/section.md"
