#!/usr/bin/env bash
# The LiDAR figures of the README: msdenoise at its defaults on generated
# airborne tiles with ground truth (tools/src/bin/msdenoise-scene.rs), scored
# per kind of point by `msdenoise-scene eval`, beside the same run with the
# surface test and the cap off and every point selected (what the tool did
# before it told surfaces from the rest).
#
#   tools/lidar_quality.sh [DIR] [POINTS]   (defaults: /tmp/msdenoise-lidar-quality, 100000)
#
# Scenes: classified (ASPRS classes), the same unclassified (every point
# class 1), and a classified one whose blocks are half forest. Figures:
# RMS distance to the true surface, output ÷ input, for ground, roofs,
# walls and ground/roof points near edges (lower is better); vegetation
# points moved; outliers flagged as noise (class 7) and other points
# flagged. The table goes into the script's section of docs/benchmarks.md
# (BENCH_DOCS=0: not).
set -euo pipefail
# shellcheck source=tools/common.sh
. "$(dirname "$0")/common.sh"
CMDLINE="$(command_line "$0" -- "$@")"
DIR=${1:-/tmp/msdenoise-lidar-quality}
POINTS=${2:-100000}
cd "$(dirname "$0")/.."
cargo build --release -q -p msdenoise -p msdenoise-tools --bins
T="$(target_dir "$(pwd)")/release"
mkdir -p "$DIR"

declare -A GEN=(
  [classified]=""
  [unclassified]="--unclassified"
  [forest]="--forest 0.5"
)
for scene in classified unclassified forest; do
  # shellcheck disable=SC2086
  "$T/msdenoise-scene" gen --points "$POINTS" ${GEN[$scene]} -o "$DIR/$scene.las" >/dev/null
  "$T/msdenoise" denoise -q "$DIR/$scene.las" -o "$DIR/$scene-out.las" --classify-noise
  "$T/msdenoise-scene" eval "$DIR/$scene.las" "$DIR/$scene-out.las" --json > "$DIR/$scene.json"
  "$T/msdenoise" denoise -q "$DIR/$scene.las" -o "$DIR/$scene-all.las" \
    --classes "$(seq -s, 0 31)" --volume-threshold off --max-displacement none
  "$T/msdenoise-scene" eval "$DIR/$scene.las" "$DIR/$scene-all.las" --json > "$DIR/$scene-all.json"
done

python3 - "$DIR" > "$DIR/section.md" <<'PY'
import json, sys
d = sys.argv[1]
print("RMS to the true surface, output ÷ input (lower is better); vegetation moved;")
print("outliers flagged as class 7 and other points flagged. *every point*: the surface")
print("test and the cap off, every class selected.\n")
print("| scene | run | ground | roofs | walls | edges | vegetation moved (p99) | outliers flagged | others flagged |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for scene in ["classified", "unclassified", "forest"]:
    for run, name in [("", "defaults"), ("-all", "every point")]:
        j = json.load(open(f"{d}/{scene}{run}.json"))
        v = j["vegetation"]
        print(f"| {scene} | {name} | {j['ground']['ratio']:.3f} | {j['roof']['ratio']:.3f} | "
              f"{j['wall']['ratio']:.3f} | {j['edges']['ratio']:.3f} | "
              f"{v['moved']} of {v['n']} ({v['p99']:.2f} m) | "
              f"{100 * j['outliers_flagged_share']:.1f} % | {j['wrongly_flagged']} of {j['points']} |")
PY
cat "$DIR/section.md"
bench_section "$(pwd)" lidar_quality.sh "LiDAR: surfaces denoised, the rest left alone" "$CMDLINE" \
  "$DIR/section.md" "$(revision "$(pwd)" src tools/src Cargo.toml Cargo.lock)"
rm -f "$DIR/section.md"
