# shellcheck shell=bash
# Helpers the tools/ scripts share; sourced, not run.

# The workspace's target directory (CARGO_TARGET_DIR and config included),
# from cargo itself. $1: the repository root.
target_dir() {
    cargo metadata --format-version 1 --no-deps --manifest-path "$1/Cargo.toml" \
        | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])'
}

# The commit of the measured code: the short hash of the last commit that
# changed any of the given paths (so a later commit that only touches docs
# or scripts does not change it), with "+uncommitted changes" when any of
# them differ from HEAD; "unknown" outside a git checkout.
# $1: the repository root; the rest: paths that make a measurement's code.
revision() {
    local root="$1" rev
    shift
    rev="$(git -C "$root" log -1 --format=%h HEAD -- "$@" 2>/dev/null)" || { echo unknown; return; }
    [[ -n "$rev" ]] || { echo unknown; return; }
    if ! git -C "$root" diff --quiet HEAD -- "$@" 2>/dev/null; then
        rev="$rev+uncommitted changes"
    fi
    echo "$rev"
}

# One line on the measurement's conditions: UTC time, the commit (as
# `revision`), cores and load. $1: the repository root; the rest: as for
# `revision`.
conditions() {
    local root="$1"
    shift
    echo "$(date -u '+%Y-%m-%d %H:%M:%S UTC'), commit $(revision "$root" "$@"), $(nproc 2>/dev/null || echo '?') cores, load $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?')"
}

# The speed targets' case: fandisk, 100 000 points, noise 0.5 % of the
# diagonal, seed 1, written to $3/noisy.ply (and the ground-truth mesh to
# $3/gt.off). $1: the repository root; $2: the release binaries' directory.
fandisk_case() {
    "$2/msdenoise-gen" --mesh "$1/tools/data/fandisk.off" --points 100000 --noise 0.005 --seed 1 \
        -o "$3/noisy.ply" --mesh-out "$3/gt.off" 2>/dev/null
}

# This machine in a few words: the CPU model and the core count.
machine() {
    local model
    model="$(sed -n 's/^model name[[:space:]]*: //p' /proc/cpuinfo 2>/dev/null | head -1)"
    echo "${model:-unknown CPU}, $(nproc 2>/dev/null || echo '?') cores"
}

# $1 as one shell word: bare when it is made of safe characters, else in
# single quotes.
shell_word() {
    if [[ "$1" =~ ^[A-Za-z0-9_./:=+,@%-]+$ ]]; then
        echo "$1"
    else
        echo "'${1//\'/\'\\\'\'}'"
    fi
}

# The command line a script was run with, as a user would type it again:
# the environment variables it honours that are set, then the script
# (relative to the repository) and its arguments.
# $1: the script's path; then the variables' names; then `--` and the
# arguments.
command_line() {
    local script="$1" words=() v
    shift
    while [[ $# -gt 0 && "$1" != -- ]]; do
        [[ -n "${!1+set}" ]] && words+=("$1=$(shell_word "${!1}")")
        shift
    done
    [[ $# -gt 0 ]] && shift
    words+=("tools/$(basename "$script")")
    for v in "$@"; do words+=("$(shell_word "$v")"); done
    echo "${words[*]}"
}

# Writes a measured section of docs/benchmarks.md: the Markdown in the file
# $5, under the heading $3 and a line naming the command ($4), the commit
# ($6), the machine, the load and the date, between the markers
# `<!-- NAME -->` and `<!-- /NAME -->` (NAME = $2, the script's file name).
# What was between the markers is replaced; a page without them gets the
# section at its end. The page is written under a temporary name and
# renamed, so an interrupted run leaves the old page. BENCH_DOCS=0 skips
# the page (a quick or partial run). $1: the repository root.
bench_section() {
    [[ "${BENCH_DOCS:-1}" == 0 ]] && return 0
    local root="$1" name="$2" title="$3" cmd="$4" body="$5" rev="$6"
    local page="$root/docs/benchmarks.md"
    mkdir -p "$root/docs"
    python3 - "$page" "$name" "$title" "$cmd" "$body" "$rev" "$(machine)" \
        "$(cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo '?')" "$(date -u +%Y-%m-%d)" <<'PY'
import os, re, sys
page, name, title, cmd, body, rev, machine, load, day = sys.argv[1:10]
start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
with open(body) as f:
    text = f.read().strip()
section = (f"{start}\n## {title}\n\n"
           f"`{cmd}` · commit {rev} · {machine}, load {load} · {day}\n\n{text}\n{end}")
old = open(page).read() if os.path.exists(page) else "# Benchmarks\n"
pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.S)
if pattern.search(old):
    new = pattern.sub(lambda _: section, old, count=1)
else:
    new = old.rstrip("\n") + "\n\n" + section + "\n"
tmp = f"{page}.tmp-{os.getpid()}"
with open(tmp, "w") as f:
    f.write(new)
os.replace(tmp, page)
PY
    echo "wrote the $name section of docs/benchmarks.md" >&2
}

# Builds tools/pcl/pcl_mls.cpp (PCL's moving least squares) into the target
# directory when it is missing or older than the source, and prints its
# path. Needs g++, pkg-config and PCL (Debian: apt-get install libpcl-dev).
# $1: the repository root.
build_pcl_mls() {
    local root="$1" target mls cflags
    target="$(target_dir "$root")"
    mls="$target/pcl_mls"
    command -v g++ >/dev/null || { echo "g++ is required to build tools/pcl/pcl_mls.cpp" >&2; return 1; }
    command -v pkg-config >/dev/null || { echo "pkg-config is required to find PCL" >&2; return 1; }
    cflags="$(pkg-config --cflags pcl_surface eigen3 2>/dev/null)" || {
        echo "PCL not found by pkg-config (pcl_surface, eigen3): install it, e.g. 'apt-get install libpcl-dev'" >&2
        return 1
    }
    if [[ ! -x "$mls" || "$root/tools/pcl/pcl_mls.cpp" -nt "$mls" ]]; then
        echo "building $mls" >&2
        # shellcheck disable=SC2086 # pkg-config's flags are words
        g++ -O2 -std=c++17 -fopenmp $cflags "$root/tools/pcl/pcl_mls.cpp" -o "$mls.tmp" \
            -lpcl_surface -lpcl_search -lpcl_kdtree -lpcl_common 2>"$target/pcl_mls.log" \
            || { cat "$target/pcl_mls.log" >&2; echo "building tools/pcl/pcl_mls.cpp failed" >&2; return 1; }
        mv "$mls.tmp" "$mls"
    fi
    echo "$mls"
}

# Builds tools/cgal/cgal_smooth.cpp (CGAL's jet smoothing and bilateral
# filter) into the target directory when it is missing or older than the
# source, and prints its path. Needs g++, CGAL's headers, Eigen and TBB
# (Debian: apt-get install libcgal-dev libeigen3-dev libtbb-dev; CGAL 5 is
# header-only). $1: the repository root.
build_cgal_smooth() {
    local root="$1" target bin cflags
    target="$(target_dir "$root")"
    bin="$target/cgal_smooth"
    command -v g++ >/dev/null || { echo "g++ is required to build tools/cgal/cgal_smooth.cpp" >&2; return 1; }
    [[ -f /usr/include/CGAL/jet_smooth_point_set.h ]] || {
        echo "CGAL's headers not found: install them, e.g. 'apt-get install libcgal-dev'" >&2
        return 1
    }
    cflags="$(pkg-config --cflags eigen3 2>/dev/null)" || {
        echo "Eigen not found by pkg-config: install it, e.g. 'apt-get install libeigen3-dev'" >&2
        return 1
    }
    if [[ ! -x "$bin" || "$root/tools/cgal/cgal_smooth.cpp" -nt "$bin" ]]; then
        echo "building $bin (about two minutes)" >&2
        # shellcheck disable=SC2086 # pkg-config's flags are words
        g++ -O2 -std=c++17 -DCGAL_LINKED_WITH_TBB $cflags "$root/tools/cgal/cgal_smooth.cpp" \
            -o "$bin.tmp" -ltbb -lgmp -lmpfr 2>"$target/cgal_smooth.log" \
            || { cat "$target/cgal_smooth.log" >&2; echo "building tools/cgal/cgal_smooth.cpp failed (libtbb-dev?)" >&2; return 1; }
        mv "$bin.tmp" "$bin"
    fi
    echo "$bin"
}
