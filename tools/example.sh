#!/usr/bin/env bash
# The README's first command: builds msdenoise, makes a noisy fandisk scan
# (100 000 points, noise 0.5 % of the diagonal) from the mesh that ships in
# tools/data, denoises it with the defaults, prints before/after figures and
# draws a quick-look picture of both (look.png).
#
#   tools/example.sh [OUT_DIR]        (default: ./example-output)
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-example-output}
mkdir -p "$out"
cargo build --release --workspace --quiet
bin=target/release
"$bin/msdenoise-gen" --mesh tools/data/fandisk.off --points 100000 --noise 0.005 --seed 1 \
    -o "$out/fandisk_noisy.ply" --mesh-out "$out/fandisk_gt.off"
"$bin/msdenoise" denoise "$out/fandisk_noisy.ply" -o "$out/fandisk_denoised.ply" \
    --report "$out/report.json" --write-segment
"$bin/msdenoise-eval" --mesh "$out/fandisk_gt.off" "$out/fandisk_denoised.ply"
"$bin/msdenoise" look "$out/fandisk_noisy.ply" "$out/fandisk_denoised.ply" -o "$out/look.png"
echo "files in $out/: fandisk_noisy.ply, fandisk_denoised.ply (with a 'segment' property), report.json, look.png"
