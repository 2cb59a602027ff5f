#!/usr/bin/env bash
# Out-of-core benchmark: synthetic airborne LiDAR scenes (msdenoise-lidar) of
# 1 M, 10 M and 100 M points through `msdenoise denoise --out-of-core` under
# /usr/bin/time -v; prints points/s, peak RSS (anonymous and file-backed, from
# the run's report), temp disk use and halo overhead; then one run under
# `prlimit --data=` set to the budget plus a margin (every out-of-core run,
# so the timed runs are the ones that show the budget holds), and
# (optionally) the in-memory path on the same input for the throughput ratio.
# Writes the ratios and the memory figures into its section of
# docs/benchmarks.md (BENCH_DOCS=0: not).
#
# Usage: tools/bench_ooc.sh [WORKDIR] [SIZES...]   (default: /tmp/msdenoise-bench 1000000 10000000 100000000)
# Env:   MEMORY=1G (budget)  MARGIN_MB=256 (prlimit margin)  INMEM=1 (also run in memory up to
#        INMEM_MAX points, default 10 M; a dense 20 M in memory takes about 19 GB)
#        DENSE=1: dense scans instead of LiDAR, fandisk sampled at noise 0.5 % of its
#        diagonal (msdenoise-gen; at 1 M points about 3 spacings, automatic k = 128),
#        PLY, into a section of their own.
#        SECTION=NAME: into the section bench_ooc.sh-NAME instead (e.g. one run at the
#        largest sizes beside the usual 1 M and 10 M).
#        TEMP_SPACE=fast|small|auto: the runs' --temp-space (default: auto).
#        PAIRS=N (with INMEM=1): N alternating out-of-core and in-memory runs per size; the
#        ratios are their medians, with the range (this machine drifts 2x from minute to
#        minute, so one run after the other can be off by that much).
#        The temp disk is also given over the input's size (goal: at most 2×).
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/tools/common.sh"
cmdline="$(command_line "$0" MEMORY MARGIN_MB INMEM INMEM_MAX DENSE SECTION TEMP_SPACE PAIRS -- "$@")"
work="${1:-/tmp/msdenoise-bench}"; shift || true
sizes=("${@:-1000000 10000000 100000000}")
read -r -a sizes <<<"${sizes[*]}"
memory="${MEMORY:-1G}"
temp_space="${TEMP_SPACE:-auto}"
margin_mb="${MARGIN_MB:-256}"
mkdir -p "$work"
(cd "$here" && cargo build --release -q --bin msdenoise && cargo build --release -q -p msdenoise-tools --bin msdenoise-lidar --bin msdenoise-gen)
# The commit of the binaries just built: a run of hours may span commits,
# and the page names what was measured, not what was checked out at its end.
rev="$(revision "$here" src tools/src Cargo.toml Cargo.lock)"
bin="$here/target/release/msdenoise"
dense="${DENSE:-0}"
if [ "$dense" = 1 ]; then ext=ply; else ext=las; fi
generate() { # N OUT
  if [ "$dense" = 1 ]; then
    "$here/target/release/msdenoise-gen" --mesh "$here/tools/data/fandisk.off" --points "$1" \
      --noise 0.005 --seed 1 -o "$2" >/dev/null
  else
    "$here/target/release/msdenoise-lidar" --points "$1" -o "$2" >/dev/null
  fi
}

bytes() { # 1G / 512M / 1024K / N -> bytes
  local v="${1^^}"; case "$v" in
    *G) echo $(( ${v%G} * 1024 * 1024 * 1024 ));; *M) echo $(( ${v%M} * 1024 * 1024 ));;
    *K) echo $(( ${v%K} * 1024 ));; *) echo "$v";; esac; }

field() { python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

limit=$(( $(bytes "$memory") + margin_mb * 1024 * 1024 ))
rows="$work/section-rows.md"
: >"$rows"
printf '%-10s %10s %12s %10s %10s %10s %10s %8s %s\n' points seconds points/s anonMiB fileMiB hwmMiB tempMiB halo% notes
for n in "${sizes[@]}"; do
  in="$work/scene-$dense-$n.$ext"
  [ -s "$in" ] || generate "$n" "$in"
  out="$work/out-$n.$ext"; rep="$work/report-$n.json"; tv="$work/time-$n.txt"
  if ! prlimit --data="$limit" /usr/bin/time -v "$bin" denoise "$in" -o "$out" --out-of-core \
      --memory "$memory" --temp-space "$temp_space" -q --report "$rep" 2>"$tv"; then
    echo "$n points: FAILED under prlimit --data=$limit (budget $memory + ${margin_mb} MiB); see $tv" >&2
    exit 1
  fi
  secs=$(field "$rep" "r['seconds']['wall']")
  printf '%-10s %10.1f %12.0f %10.0f %10.0f %10.0f %10.0f %8.1f %s\n' "$n" "$secs" \
    "$(field "$rep" "r['points']/r['seconds']['wall']")" \
    "$(field "$rep" "r['memory']['peak_rss_anon_bytes']/2**20")" \
    "$(field "$rep" "r['memory']['peak_rss_file_bytes']/2**20")" \
    "$(awk '/Maximum resident/ {print $6/1024}' "$tv")" \
    "$(field "$rep" "r['memory']['temp_bytes_peak']/2**20")" \
    "$(field "$rep" "100*r['tiled']['halo_overhead']")" \
    "tiles=$(field "$rep" "r['tiled']['tiles']") reprocessed=$(field "$rep" "r['tiled']['reprocessed_points']")"
  ratio="—"; same="—"
  if [ "${INMEM:-0}" = 1 ] && [ "$n" -le "${INMEM_MAX:-10000000}" ]; then
    /usr/bin/time -v "$bin" denoise "$in" -o "$work/mem-$n.$ext" -q --memory 64G --report "$work/mem-$n.json" 2>"$work/time-mem-$n.txt"
    ms=$(field "$work/mem-$n.json" "r['seconds']['wall']")
    same=$(cmp -s "$out" "$work/mem-$n.$ext" && echo identical || echo DIFFERENT)
    printf '%-10s %10.1f %12.0f %10s %10s %10.0f %10s %8s %s\n' "$n" "$ms" "$(python3 -c "print($n/$ms)")" - - \
      "$(awk '/Maximum resident/ {print $6/1024}' "$work/time-mem-$n.txt")" - - "in memory; output $same"
    rm -f "$work/mem-$n.$ext"
    # Throughput out of core over throughput in memory = the inverse ratio of the wall times;
    # and of the CPU times (user + system), steadier on a loaded machine. One pair per round,
    # the out-of-core run first, as above.
    cpu() { awk '/User time|System time/ {s += $NF} END {print s}' "$1"; }
    pairs="$(python3 -c "print($ms / $secs, $(cpu "$work/time-mem-$n.txt") / $(cpu "$tv"))")"
    for _ in $(seq 2 "${PAIRS:-1}"); do
      prlimit --data="$limit" /usr/bin/time -v "$bin" denoise "$in" -o "$out" --out-of-core \
        --memory "$memory" --temp-space "$temp_space" -q --report "$work/pair.json" 2>"$work/time-pair.txt"
      /usr/bin/time -v "$bin" denoise "$in" -o "$work/mem-$n.$ext" -q --memory 64G \
        --report "$work/mem-pair.json" 2>"$work/time-mem-pair.txt"
      rm -f "$work/mem-$n.$ext"
      pairs="$pairs
$(python3 -c "print($(field "$work/mem-pair.json" "r['seconds']['wall']") / $(field "$work/pair.json" "r['seconds']['wall']"), $(cpu "$work/time-mem-pair.txt") / $(cpu "$work/time-pair.txt"))")"
    done
    ratio="$(python3 -c '
import statistics, sys
rows = [tuple(map(float, l.split())) for l in sys.argv[1].splitlines()]
wall, cpu = [r[0] for r in rows], [r[1] for r in rows]
span = f" ({min(wall):.2f}–{max(wall):.2f}×, {len(rows)} pairs)" if len(rows) > 1 else ""
print(f"{statistics.median(wall):.2f}×{span} (CPU {statistics.median(cpu):.2f}×)")' "$pairs")"
    echo "$n points: throughput out of core ÷ in memory $ratio"
  fi
  # Time per point against the first size's, in this run: linear in n is 1.00×.
  [ -n "${first_per_point:-}" ] || first_per_point=$(python3 -c "print($secs / $n)")
  python3 - "$rep" "$ratio" "$same" "$first_per_point" "$(stat -c %s "$in")" >>"$rows" <<'PY'
import json, sys
r, ratio, same = json.load(open(sys.argv[1])), sys.argv[2], sys.argv[3]
m, t = r["memory"], r["tiled"]
mib = lambda b: f"{b / 2**20:.0f} MiB"
count = f"{r['points']:,}".replace(",", " ")
wall = r["seconds"]["wall"]
wall_s = f"{wall:.1f}" if wall < 100 else f"{wall:.0f}"
per_point = f"{wall / r['points'] / float(sys.argv[4]):.2f}×"
print(f"| {count} | {t['tiles']} | {wall_s} s | {per_point} | {ratio} | {same} | {mib(m['peak_rss_anon_bytes'])} | "
      f"{mib(m['peak_rss_file_bytes'])} | {mib(m['peak_page_cache_bytes'])} | "
      f"{mib(m['temp_bytes_peak'])} ({m['temp_bytes_peak'] / int(sys.argv[5]):.2f}×{', small' if t['regions_rebuilt'] else ''}) | "
      f"{100 * t['halo_overhead']:.1f} % | "
      f"{t['reprocessed_points']} |")
PY
  settings="k = $(field "$rep" "r['settings']['k']"), $(field "$rep" "r['settings']['iterations']") passes"
  rm -f "$out"
done

echo "every out-of-core run above ran under prlimit --data=$limit (budget $memory + ${margin_mb} MiB)"

{
  if [ "$dense" = 1 ]; then
    echo "Dense scans: fandisk sampled by \`msdenoise-gen --noise 0.005\` (noise 0.5 % of the diagonal), PLY," \
      "automatic settings ($settings at the largest size)," \
      "\`msdenoise denoise --out-of-core --memory $memory\` under \`prlimit --data=\` the budget plus $margin_mb MiB."
  else
  echo "Synthetic airborne scenes (\`msdenoise-lidar\`, LAS 1.4 point format 6), automatic settings ($settings" \
    "at the largest size), \`msdenoise denoise --out-of-core --memory $memory\` under" \
    "\`prlimit --data=\` the budget plus $margin_mb MiB, so each run shows that the budget holds."
  fi
  echo "The in-memory path, run on the same input with \`INMEM=1\` (up to 10 M points), gives the"
  echo "throughput ratio and the output to compare byte for byte. Anonymous RSS is the program's own"
  echo "memory; file-backed RSS is page cache (the mapped input and the per-point arrays), which the"
  echo "kernel reclaims under pressure; *page cache* is all of the run's files' pages in the cache,"
  echo "mapped or not (at stage ends, before the run trims them once the files outgrow the budget)."
  echo
  echo "*Wall* is the out-of-core run's (seconds on this machine, which drifts: compare rows, not"
  echo "runs of other days); *per point* is its time per point over the first row's, in the same run"
  echo "(time linear in n: 1.00×)."
  echo
  echo "*Temp disk* is the peak of the run's temp files, and over the input's size; \`--temp-space $temp_space\`"
  echo "(*small*: the run rebuilt its regions and ranges in every pass instead of storing them)."
  echo
  echo "| points | tiles | wall | per point | throughput, out of core ÷ in memory (wall; CPU) | output against in memory | peak anonymous RSS | peak file-backed RSS | page cache | temp disk | halo overhead | re-processed points |"
  echo "| ---: | ---: | ---: | ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: |"
  cat "$rows"
} >"$work/section.md"
if [ "$dense" = 1 ]; then name=bench_ooc.sh-dense title="Out of core: dense scans"
else name=bench_ooc.sh title="Out of core: airborne LiDAR scenes"; fi
if [ -n "${SECTION:-}" ]; then name="bench_ooc.sh-$SECTION" title="$title (${sizes[*]} points)"; fi
bench_section "$here" "$name" "$title" "$cmdline" "$work/section.md" \
  "$rev"
rm -f "$rows" "$work/section.md"
