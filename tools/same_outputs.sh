#!/usr/bin/env bash
# Prints the md5 of every output of a fixed set of runs: the example's
# fandisk case at three noise levels and four methods, the out-of-core path
# with new fields, a synthetic LiDAR scene through LAS, LAZ and cross-format
# paths, ASCII PLY and XYZ, and the SSE2 build (MSDENOISE_ISA=baseline).
# Two commits that print the same lines give the same bytes on all of them:
# the check for a change that must not change results (a restructuring).
#
#   tools/same_outputs.sh [--no-build] > before.md5
#   ... change ...
#   tools/same_outputs.sh > after.md5 && diff before.md5 after.md5
#
# Takes about a minute after the build. Work files go to a temporary
# directory removed at the end.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/common.sh"

build=1
[[ "${1:-}" == "--no-build" ]] && build=0
if [[ $build -eq 1 ]]; then
    cargo build --release --workspace --quiet --manifest-path "$root/Cargo.toml" >&2
fi
bin="$(target_dir "$root")/release"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"

md() { printf '%s  %s\n' "$(md5sum <"$1" | cut -d' ' -f1)" "$2"; }
den() { "$bin/msdenoise" denoise -q "$@"; }

# The generator writes the mesh's path into a PLY comment, which the
# outputs keep: a relative path makes them the same in every checkout.
cp "$root/tools/data/fandisk.off" fandisk.off
for noise in 0.002 0.005 0.01; do
    "$bin/msdenoise-gen" --mesh fandisk.off --points 100000 --noise "$noise" \
        --seed 1 -o "f$noise.ply" 2>/dev/null
    for m in meanshift trilateral bilateral laplacian; do
        extra=()
        [[ $m == meanshift ]] && extra=(--write-segment)
        den "f$noise.ply" -o out.ply --method "$m" "${extra[@]}"
        md out.ply "fandisk noise $noise --method $m ${extra[*]}"
    done
done
den f0.005.ply -o out.ply --out-of-core --tile-points 20000 --write-segment --write-normal --write-displacement
md out.ply "fandisk noise 0.005 out of core, tiles of 20000, all new fields"
den f0.005.ply -o out.ply --write-segment --write-normal --write-displacement
md out.ply "fandisk noise 0.005 in memory, all new fields"
MSDENOISE_ISA=baseline den f0.005.ply -o out.ply --write-segment
md out.ply "fandisk noise 0.005 MSDENOISE_ISA=baseline"
den f0.005.ply -o out.las
md out.las "fandisk noise 0.005 PLY -> LAS"
den f0.005.ply -o out.xyz
md out.xyz "fandisk noise 0.005 PLY -> XYZ"
den out.xyz -o out2.xyz
md out2.xyz "fandisk XYZ -> XYZ"
den out.xyz -o out2.xyz --out-of-core --tile-points 20000
md out2.xyz "fandisk XYZ -> XYZ out of core"

"$bin/msdenoise-lidar" --points 200000 --seed 3 -o scene.las >/dev/null
"$bin/msdenoise-lidar" --points 200000 --seed 3 -o scene.laz >/dev/null
den scene.las -o out.las
md out.las "lidar 200k LAS -> LAS"
den scene.las -o out.las --out-of-core --tile-points 30000
md out.las "lidar 200k LAS -> LAS out of core"
den scene.las -o out.las --out-of-core --tile-points 30000 --write-segment --write-displacement
md out.las "lidar 200k LAS -> LAS out of core, segment and displacement"
den scene.laz -o out.laz
md out.laz "lidar 200k LAZ -> LAZ"
den scene.laz -o out.laz --out-of-core --tile-points 30000 --write-normal
md out.laz "lidar 200k LAZ -> LAZ out of core, normals"
den scene.las -o out.ply
md out.ply "lidar 200k LAS -> PLY"
den scene.las -o out.ply --out-of-core --tile-points 30000
md out.ply "lidar 200k LAS -> PLY out of core"

# ASCII PLY: the XYZ output's first three columns with a PLY header.
python3 - out.xyz ascii.ply <<'PY'
import sys
rows = [l.split()[:3] for l in open(sys.argv[1]) if l[:1] not in "#/x" and l.strip()]
with open(sys.argv[2], "w") as f:
    f.write("ply\nformat ascii 1.0\nelement vertex %d\nproperty double x\nproperty double y\nproperty double z\nproperty uchar quality\nend_header\n" % len(rows))
    for i, r in enumerate(rows):
        f.write("%s %s %s %d\n" % (r[0], r[1], r[2], i % 251))
PY
den ascii.ply -o out.ply
md out.ply "ASCII PLY -> PLY"
den ascii.ply -o out.ply --out-of-core --tile-points 20000 --write-segment
md out.ply "ASCII PLY -> PLY out of core, segment"
