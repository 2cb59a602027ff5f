#!/usr/bin/env bash
# msdenoise against PCL's moving least squares on a generated airborne tile
# (msdenoise-scene, classified, σ = 5 cm), the peer given only the ground
# and building points (classes 2 and 6, as a LiDAR user would hand it
# them) and every other point left as it was; msdenoise at its defaults
# on the whole tile. Both outputs scored per kind by `msdenoise-scene eval`
# (RMS to the true surface, output ÷ input: lower is better).
#
#   tools/lidar_peers.sh [DIR] [POINTS] [RADII]
#     (defaults: /tmp/msdenoise-lidar-peers, 100000, "0.7 1.0 1.5 2.0" metres)
#
# PCL's MLS: tools/pcl/pcl_mls.cpp (polynomial order 2, projection of each
# input point, 2 threads), on coordinates relative to the tile's corner (PCL
# works in float32). Needs g++, PCL (apt-get install libpcl-dev) and python
# with numpy and laspy (installed with pip when missing). The table goes into
# the script's section of docs/benchmarks.md (BENCH_DOCS=0: not).
set -euo pipefail
# shellcheck source=tools/common.sh
. "$(dirname "$0")/common.sh"
CMDLINE="$(command_line "$0" -- "$@")"
DIR=${1:-/tmp/msdenoise-lidar-peers}
POINTS=${2:-100000}
RADII=${3:-0.7 1.0 1.5 2.0}
cd "$(dirname "$0")/.."
root="$(pwd)"
python3 -c 'import numpy, laspy' 2>/dev/null || python3 -m pip install -q numpy laspy
cargo build --release -q -p msdenoise -p msdenoise-tools --bins
T="$(target_dir "$root")/release"
mls="$(build_pcl_mls "$root")"
mkdir -p "$DIR"

"$T/msdenoise-scene" gen --points "$POINTS" -o "$DIR/scene.las" >/dev/null
"$T/msdenoise" denoise -q "$DIR/scene.las" -o "$DIR/ours.las" --classify-noise
"$T/msdenoise-scene" eval "$DIR/scene.las" "$DIR/ours.las" --json > "$DIR/ours.json"

# The ground and building points as pcl_mls reads them: binary PLY, nine
# doubles a vertex (x y z, then two copies standing in for the ground truth
# and the input, which pcl_mls carries along).
python3 - "$DIR" <<'PY'
import sys, numpy as np, laspy
d = sys.argv[1]
las = laspy.read(f"{d}/scene.las")
sel = np.isin(np.asarray(las.classification), [2, 6])
xyz = np.stack([las.x, las.y, las.z], axis=1)[sel]
corner = xyz.min(axis=0)
np.save(f"{d}/corner.npy", corner)
np.save(f"{d}/selected.npy", sel)
local = xyz - corner
v = np.concatenate([local, local, local], axis=1).astype("<f8")
names = ["x", "y", "z", "gt_x", "gt_y", "gt_z", "in_x", "in_y", "in_z"]
header = "ply\nformat binary_little_endian 1.0\nelement vertex %d\n" % len(v)
header += "".join(f"property double {n}\n" for n in names) + "end_header\n"
with open(f"{d}/selected.ply", "wb") as f:
    f.write(header.encode())
    f.write(v.tobytes())
PY

for r in $RADII; do
  "$mls" "$DIR/selected.ply" "$DIR/pcl-$r.ply" "$r" 2 >/dev/null
  # Back into a copy of the tile: the selected points moved, the others not.
  python3 - "$DIR" "$r" <<'PY'
import sys, numpy as np, laspy
d, r = sys.argv[1], sys.argv[2]
las = laspy.read(f"{d}/scene.las")
sel, corner = np.load(f"{d}/selected.npy"), np.load(f"{d}/corner.npy")
with open(f"{d}/pcl-{r}.ply", "rb") as f:
    data = f.read()
body = data[data.index(b"end_header\n") + len(b"end_header\n"):]
v = np.frombuffer(body, dtype="<f8").reshape(-1, 9)[:, :3] + corner
x, y, z = np.array(las.x), np.array(las.y), np.array(las.z)
x[sel], y[sel], z[sel] = v[:, 0], v[:, 1], v[:, 2]
las.x, las.y, las.z = x, y, z
las.write(f"{d}/pcl-{r}.las")
PY
  "$T/msdenoise-scene" eval "$DIR/scene.las" "$DIR/pcl-$r.las" --json > "$DIR/pcl-$r.json"
done

python3 - "$DIR" "$RADII" > "$DIR/section.md" <<'PY'
import json, sys
d, radii = sys.argv[1], sys.argv[2].split()
print("RMS to the true surface, output ÷ input (lower is better), on a classified")
print("`msdenoise-scene` tile; PCL's MLS given only the ground and building points.\n")
print("| run | ground | roofs | walls | edges | vegetation moved |")
print("| --- | --- | --- | --- | --- | --- |")
rows = [("msdenoise, defaults", "ours")] + [(f"PCL MLS, r = {r} m", f"pcl-{r}") for r in radii]
for name, f in rows:
    j = json.load(open(f"{d}/{f}.json"))
    print(f"| {name} | {j['ground']['ratio']:.3f} | {j['roof']['ratio']:.3f} | "
          f"{j['wall']['ratio']:.3f} | {j['edges']['ratio']:.3f} | {j['vegetation']['moved']} |")
PY
cat "$DIR/section.md"
bench_section "$root" lidar_peers.sh "LiDAR: msdenoise against PCL's MLS" "$CMDLINE" \
  "$DIR/section.md" "$(revision "$root" src tools/src tools/pcl Cargo.toml Cargo.lock)"
rm -f "$DIR/section.md"
