#!/usr/bin/env bash
# Regenerates the sanity figures of tools/README.md: noisy fandisk clouds
# (100 000 points, seed 1) at three noise levels and each analytic shape,
# evaluated as they are (input figures only; no denoiser involved).
# Usage: tools/sanity.sh [WORKDIR]   (default: a fresh temporary directory,
# removed at the end; a WORKDIR given is kept)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/common.sh"
if [[ $# -ge 1 ]]; then
    work="$1"
    mkdir -p "$work"
else
    work="$(mktemp -d)"
    trap 'rm -rf "$work"' EXIT
fi
cargo build --release -q -p msdenoise-tools --manifest-path "$root/Cargo.toml"
bin="$(target_dir "$root")/release"
gen="$bin/msdenoise-gen"
eval="$bin/msdenoise-eval"

echo "work dir: $work"
printf '%-10s %-6s %10s %10s %10s %9s %8s %8s\n' model noise sigma p2m_mean p2m_rms normal_deg gen_s eval_s
row() { # name noise gen-args...
    local name="$1" noise="$2"; shift 2
    local out="$work/${name}_${noise}.ply" gt="$work/${name}_gt.off"
    local t0 t1 t2 json
    t0=$(date +%s.%N)
    "$gen" "$@" --points 100000 --noise "$noise" --seed 1 -o "$out" --mesh-out "$gt" 2>/dev/null
    t1=$(date +%s.%N)
    json=$("$eval" --mesh "$gt" "$out" --json)
    t2=$(date +%s.%N)
    python3 - "$json" "$noise" "$name" "$t0" "$t1" "$t2" "$out" <<'PY'
import json, sys, re
r = json.loads(sys.argv[1]); noise, name = sys.argv[2], sys.argv[3]
t0, t1, t2 = map(float, sys.argv[4:7])
head = open(sys.argv[7], 'rb').read(2000).decode('latin1')
sigma = float(re.search(r'sigma (\S+)', head).group(1)) / 1e-3
print(f"{name:<10} {noise:<6} {sigma:10.4f} {r['input_p2m_mean']:10.4f} {r['input_p2m_rms']:10.4f} "
      f"{r['input_normal_err_deg']:9.3f} {t1-t0:8.3f} {t2-t1:8.3f}")
PY
}
for nz in 0.002 0.005 0.01; do
    row fandisk "$nz" --mesh "$here/data/fandisk.off"
done
for s in plane sphere cube terrain; do
    row "$s" 0.005 --shape "$s"
done
