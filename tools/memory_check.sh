#!/usr/bin/env bash
# Memory under pressure (issue: "a >= 20 M-point input under prlimit --data= at
# the budget plus a small margin completes with the same output as an
# unconstrained run"). Generates a synthetic LiDAR scene, denoises it out of
# core once without a limit and once under `prlimit --data=BUDGET+MARGIN`,
# compares the two outputs byte for byte and prints both runs' peak memory.
#
# Usage: tools/memory_check.sh [WORKDIR] [POINTS]   (default: /tmp/msdenoise-memcheck 20000000)
# Env:   MEMORY=1G (the --memory budget)  MARGIN_MB=128
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:-/tmp/msdenoise-memcheck}"
n="${2:-20000000}"
memory="${MEMORY:-1G}"
margin_mb="${MARGIN_MB:-128}"
mkdir -p "$work"
(cd "$here" && cargo build --release -q --bin msdenoise && cargo build --release -q -p msdenoise-tools --bin msdenoise-lidar)
bin="$here/target/release/msdenoise"
gen="$here/target/release/msdenoise-lidar"
bytes() { local v="${1^^}"; case "$v" in
  *G) echo $(( ${v%G} * 1024 * 1024 * 1024 ));; *M) echo $(( ${v%M} * 1024 * 1024 ));; *) echo "$v";; esac; }
limit=$(( $(bytes "$memory") + margin_mb * 1024 * 1024 ))
in="$work/scene-$n.las"
[ -s "$in" ] || "$gen" --points "$n" -o "$in"
field() { python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }
run() { # NAME [prlimit...]
  local name=$1; shift
  /usr/bin/time -f '%e %M' -o "$work/time-$name.txt" "$@" "$bin" denoise "$in" -o "$work/out-$name.las" \
    --out-of-core --memory "$memory" -q --report "$work/report-$name.json"
  read -r secs hwm <"$work/time-$name.txt"
  printf '%-12s %8.1f s  peak anon %6.0f MiB  peak file %6.0f MiB  max RSS %6.0f MiB\n' "$name" "$secs" \
    "$(field "$work/report-$name.json" "r['memory']['peak_rss_anon_bytes']/2**20")" \
    "$(field "$work/report-$name.json" "r['memory']['peak_rss_file_bytes']/2**20")" "$((hwm / 1024))"
}
echo "$n points, --memory $memory, prlimit --data=$limit bytes"
run unlimited
run limited prlimit --data="$limit"
if cmp -s "$work/out-unlimited.las" "$work/out-limited.las"; then
  echo "outputs identical"
else
  echo "OUTPUTS DIFFER" >&2; exit 1
fi
