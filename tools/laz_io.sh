#!/usr/bin/env bash
# Issue #3's LAZ figure: the LAZ reading and writing done by
# `msdenoise denoise in.laz -o out.laz --out-of-core` against the time the
# las crate alone needs to decode the same file and encode its points again
# (tools/src/bin/msdenoise-lazbench.rs).
#
#   tools/laz_io.sh [DIR] [POINTS]     (defaults: /tmp/msdenoise-laz-io, 1000000)
#
# Definition. msdenoise's LAZ I/O = the report's seconds.read (the one
# validated, sequential decode of the input, its positions and raw records
# written to the temp directory) + seconds.write (the streamed output pass:
# the cached records read back, X, Y, Z replaced, encoded by the las crate's
# writer, synced and renamed into place). The denoising in between is not
# I/O and is not counted. The baseline is the best of RUNS runs of the bare
# decode + re-encode, with the crate's defaults (parallel decoder and
# encoder) and synced like msdenoise's output; the unsynced and sequential
# baselines are printed too. Ratio = msdenoise LAZ I/O / baseline.
set -euo pipefail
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

best() { # best total of RUNS bare runs with the given options
  local b=""
  for _ in $(seq "$RUNS"); do
    local j
    j=$("$T/msdenoise-lazbench" "$IN" -o "$DIR/bare.laz" "$@")
    b=$(python3 -c 'import json,sys; j=json.loads(sys.argv[1]); t=j["seconds_decode"]+j["seconds_encode"]+j["seconds_open"]; b=sys.argv[2]; print(min(t, float(b)) if b else t)' "$j" "$b")
  done
  echo "$b"
}
BARE_SYNC=$(best --sync)
BARE=$(best)
BARE_SEQ=$(best --sequential)

IO=""
for _ in $(seq "$RUNS"); do
  "$T/msdenoise" denoise "$IN" -o "$DIR/out.laz" --out-of-core -q --tmp-dir "$DIR" --report "$DIR/r.json"
  IO=$(python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); t=r["seconds"]["read"]+r["seconds"]["write"]; b=sys.argv[2]; print(min(t, float(b)) if b else t)' "$DIR/r.json" "$IO")
done
python3 - "$DIR/r.json" "$IO" "$BARE_SYNC" "$BARE" "$BARE_SEQ" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
io, bs, b, bq = map(float, sys.argv[2:6])
print(f"last msdenoise run: read {r['seconds']['read']:.2f} s, write {r['seconds']['write']:.2f} s "
      f"(written by: {r['output_written_by']}), wall {r['seconds']['wall']:.1f} s")
print(f"msdenoise LAZ I/O (best read + write): {io:.2f} s")
print(f"las crate bare decode + encode, parallel, synced:   {bs:.2f} s  -> ratio {io / bs:.2f}")
print(f"las crate bare decode + encode, parallel, unsynced: {b:.2f} s  -> ratio {io / b:.2f}")
print(f"las crate bare decode + encode, sequential:         {bq:.2f} s  -> ratio {io / bq:.2f}")
PY
rm -f "$DIR/bare.laz" "$DIR/out.laz"
