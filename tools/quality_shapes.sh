#!/usr/bin/env bash
# The shapes where a neighbourhood is coarser than the geometry (#18): a
# thin plate and a fin whose thickness is a few noise σ, an organic relief,
# and fandisk at mild noise. For each, msdenoise at its defaults against
# CGAL's jet smoothing, CGAL's bilateral filter and PCL's moving least
# squares, each peer over a small sweep of its size parameter with its best
# value per metric (lower is better for all four: p2m RMS, normal error,
# sharp RMS, tangential drift L2), and msdenoise's noise estimate against
# the true σ. Prints a Markdown table and writes it into its section of
# docs/benchmarks.md (BENCH_DOCS=0: stdout only); progress on stderr.
#
# Usage: tools/quality_shapes.sh [--keep DIR] [--no-build] [--no-peers] [-- DENOISE_OPTIONS...]
#
#   CASES    the cases, NAME:GENERATOR_OPTIONS with commas for spaces
#            (default: thin plates 4σ and 3σ thick, fin and organic at σ = 0.5 %,
#            fandisk at 0.2 %)
#   POINTS   points per cloud (default 100000); SEED generator seed (default 1)
#   JET_K    CGAL jet smoothing's k values (default "24 48 96")
#   BIL_K    CGAL bilateral filter's k values (default "24 48 96"; 3 iterations)
#   PCL_R    PCL MLS radii, unit-box lengths (default "0.015 0.025 0.035")
#   --keep DIR   keep clouds, outputs and JSON in DIR (else a temporary directory)
#   --no-peers   msdenoise only (the peers' rows are left out)
#   PEERS_FROM   a results.json of an earlier run (--keep DIR) whose peers'
#            figures are reused for the cases of the same name, generator
#            options, points and seed (the peers do not change with
#            msdenoise's code: a quarter of an hour saved)
#
# The peers need g++ with CGAL (libcgal-dev, libtbb-dev) and PCL
# (libpcl-dev); they are built by common.sh's build_cgal_smooth and
# build_pcl_mls. A whole run takes 15–30 minutes on 2 cores (CGAL's
# bilateral filter at k = 96 is most of it).
set -euo pipefail
die() { echo "quality_shapes.sh: error: $*" >&2; exit 1; }
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
# shellcheck source=tools/common.sh
. "$here/common.sh"
cmdline="$(command_line "$0" CASES POINTS SEED JET_K BIL_K PCL_R PEERS_FROM -- "$@")"

cases="${CASES:-thin-plate:--shape,thin-plate,--thickness,4,--noise,0.005 thin-plate-3:--shape,thin-plate,--thickness,3,--noise,0.005 fin:--shape,fin,--thickness,4,--noise,0.005 organic:--shape,organic,--noise,0.005 fandisk:--mesh,$here/data/fandisk.off,--noise,0.002}"
points="${POINTS:-100000}"
seed="${SEED:-1}"
jet_k="${JET_K:-24 48 96}"
bil_k="${BIL_K:-24 48 96}"
pcl_r="${PCL_R:-0.015 0.025 0.035}"
keep=""
build=1
peers=1
extra=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --keep) [[ $# -ge 2 ]] || die "--keep needs a directory"; keep="$2"; shift 2 ;;
        --no-build) build=0; shift ;;
        --no-peers) peers=0; shift ;;
        -h|--help) sed -n '2,/^set -euo/{/^set -euo/d;s/^# \{0,1\}//;p}' "$0"; exit 0 ;;
        --) shift; extra=("$@"); break ;;
        *) die "unknown option '$1' (denoiser options go after '--'; see --help)" ;;
    esac
done
[[ "$points" =~ ^[1-9][0-9]*$ ]] || die "POINTS must be a positive integer, got '$points'"
[[ "$seed" =~ ^[0-9]+$ ]] || die "SEED must be a non-negative integer, got '$seed'"

if [[ $build -eq 1 ]]; then
    cargo build --release --workspace --quiet --manifest-path "$root/Cargo.toml" >&2 \
        || die "cargo build --release --workspace failed"
fi
bin="$(target_dir "$root")/release"
cgal=""
mls=""
peers_from="${PEERS_FROM:-}"
[[ -z "$peers_from" || -f "$peers_from" ]] || die "PEERS_FROM: no file '$peers_from'"
if [[ $peers -eq 1 && -z "$peers_from" ]]; then
    cgal="$(build_cgal_smooth "$root")" || die "no CGAL peer (--no-peers runs without)"
    mls="$(build_pcl_mls "$root")" || die "no PCL peer (--no-peers runs without)"
fi
if [[ -n "$keep" ]]; then
    mkdir -p "$keep"
    work="$(cd "$keep" && pwd)"
else
    work="$(mktemp -d "${TMPDIR:-/tmp}/quality_shapes.XXXXXX")"
    trap 'rm -rf -- "$work"' EXIT
fi
echo "work dir: $work" >&2
# Private copies: a concurrent build cannot swap a binary mid-table.
mkdir -p "$work/bin"
cp "$bin/msdenoise" "$bin/msdenoise-gen" "$bin/msdenoise-eval" "$work/bin/"

code=(src tools/src tools/cgal tools/pcl tools/data Cargo.toml Cargo.lock)
python3 - "$work" "$cgal" "$mls" "$points" "$seed" "$cases" "$jet_k" "$bil_k" "$pcl_r" "$peers_from" \
    "${extra[@]+"${extra[@]}"}" >"$work/table.md" <<'PY'
import json, re, subprocess, sys
work, cgal, mls, points, seed, cases, jet_k, bil_k, pcl_r, peers_from = sys.argv[1:11]
extra = sys.argv[11:]
earlier = {}
if peers_from:
    for r in json.load(open(peers_from)):
        earlier[(r["name"], r["gen"], r.get("points"), r.get("seed"))] = r["peers"]
b = f"{work}/bin"
METRICS = [("p2m_rms", "p2m RMS", 3), ("normal_err_deg", "normal error (°)", 2),
           ("sharp_rms", "sharp RMS", 3), ("drift_l2", "drift L2", 3)]

def log(*a):
    print(*a, file=sys.stderr, flush=True)

def run(cmd, **kw):
    return subprocess.run(cmd, check=True, text=True, **kw)

def evaluate(gt, cloud):
    return json.loads(run([f"{b}/msdenoise-eval", "--mesh", gt, cloud, "--json"],
                          capture_output=True).stdout)

rows = []
for case in cases.split():
    name, _, opts = case.partition(":")
    gen = opts.split(",")
    noisy, gt = f"{work}/{name}.ply", f"{work}/{name}.off"
    g = run([f"{b}/msdenoise-gen", *gen, "--points", points, "--seed", seed, "-o", noisy,
             "--mesh-out", gt], capture_output=True)
    sigma = float(re.search(r"sigma ([0-9.e+-]+)", g.stderr).group(1))
    log(f"== {name}: {g.stderr.strip()}")
    inp = evaluate(gt, noisy)
    out, rep = f"{work}/{name}_msdenoise.ply", f"{work}/{name}_msdenoise.json"
    run([f"{b}/msdenoise", "denoise", noisy, "-o", out, "--quiet", "--report", rep, *extra])
    s = json.load(open(rep))["settings"]
    ours = evaluate(gt, out)
    log(f"   msdenoise: k {s['k']}, {s['iterations']} passes, σ estimate {s['noise']['sigma']:.4e} "
        f"(true {sigma:.4e}): p2m {ours['p2m_rms']:.3f}")
    peers = earlier.get((name, " ".join(gen), points, seed), {})
    if peers_from and not peers:
        sys.exit(f"PEERS_FROM has no peers' figures for {name} at these options")
    if cgal:
        for label, method, values in (("CGAL jet smoothing", "jet", jet_k), ("CGAL bilateral", "bilateral", bil_k)):
            for k in values.split():
                o = f"{work}/{name}_{method}_{k}.ply"
                run([cgal, method, noisy, o, k], stdout=subprocess.DEVNULL)
                peers.setdefault(label, []).append((f"k = {k}", evaluate(gt, o)))
                log(f"   {label} k {k}: p2m {peers[label][-1][1]['p2m_rms']:.3f}")
    if mls:
        for r in pcl_r.split():
            o = f"{work}/{name}_mls_{r}.ply"
            run([mls, noisy, o, r, "2"], stdout=subprocess.DEVNULL)
            peers.setdefault("PCL MLS", []).append((f"r = {r}", evaluate(gt, o)))
            log(f"   PCL MLS r {r}: p2m {peers['PCL MLS'][-1][1]['p2m_rms']:.3f}")
    rows.append(dict(name=name, gen=" ".join(gen), points=points, seed=seed, sigma=sigma, input=inp, ours=ours, settings=s, peers=peers))
json.dump(rows, open(f"{work}/results.json", "w"), indent=1)

def cell(e, key, nd):
    v = e.get(key)
    return "—" if v is None else f"{v:.{nd}f}"

opts = f"`{' '.join(extra)}`" if extra else "defaults"
print(f"{int(points):_} points, ".replace("_", " ")
      + f"seed {seed}; lengths in 1e-3 of the unit box; msdenoise at {opts}; "
      "each peer's row is its best value per metric over its sweep (the value's setting beside it); "
      "**bold**: the best of msdenoise and the peers' bests. σ estimate: msdenoise's noise estimate "
      "÷ the true σ (`--report`'s settings.noise.sigma).")
print()
print("| shape | | " + " | ".join(m[1] for m in METRICS) + " | k, passes | σ estimate |")
print("| --- | --- |" + " ---: |" * (len(METRICS) + 2))
for r in rows:
    best = {}
    for key, _, _ in METRICS:
        vals = [r["ours"].get(key)] + [e.get(key) for runs in r["peers"].values() for _, e in runs]
        vals = [v for v in vals if v is not None]
        best[key] = min(vals) if vals else None
    def mark(v, key, nd, note=""):
        if v is None:
            return "—"
        t = f"{v:.{nd}f}"
        return (f"**{t}**" if v == best[key] else t) + note
    # A mesh by its file name: the checkout's path means nothing to a reader.
    gen_text = re.sub(r"--mesh \S*/", "--mesh ", r["gen"])
    shape = f"{r['name']} (`{gen_text}`)"
    i = r["input"]
    print(f"| {shape} | noisy input | {cell(i, 'input_p2m_rms', 3)} | {cell(i, 'input_normal_err_deg', 2)} | "
          f"{cell(i, 'input_sharp_rms', 3)} | — | — | — |")
    s = r["settings"]
    est = s["noise"]["sigma"] / r["sigma"]
    print(f"| | **msdenoise** | " + " | ".join(mark(r["ours"].get(k), k, nd) for k, _, nd in METRICS)
          + f" | {s['k']}, {s['iterations']} | {est:.2f} |")
    for label, runs in r["peers"].items():
        cells = []
        for key, _, nd in METRICS:
            cand = [(e[key], setting) for setting, e in runs if e.get(key) is not None]
            if not cand:
                cells.append("—")
                continue
            v, setting = min(cand)
            cells.append(mark(v, key, nd, f" ({setting})"))
        print(f"| | {label} | " + " | ".join(cells) + " | | |")
PY
cat "$work/table.md"
bench_section "$root" quality_shapes.sh "Quality: thin parts, organic relief, mild noise, against CGAL and PCL" \
    "$cmdline" "$work/table.md" "$(revision "$root" "${code[@]}")"
