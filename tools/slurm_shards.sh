#!/usr/bin/env bash
# A Slurm job array over a catalog's shards: each array task runs one
# `msdenoise denoise --shard I/N`, N being the array's size; the union of
# the tasks' outputs is the bytes of one run over the whole catalog.
#
# Usage:  msdenoise denoise TILES/ --out-dir OUT/ --write-plan plan.json   # once
#         sbatch --array=1-N tools/slurm_shards.sh TILES/ OUT/ plan.json [DENOISE_OPTIONS...]
# The options after the plan must be the ones the plan was made with.
# Env: MSDENOISE (the binary; default: msdenoise on PATH). Outside Slurm,
# SLURM_ARRAY_TASK_ID and SLURM_ARRAY_TASK_COUNT can be set by hand (the
# tests run it so). A failed task can be re-run alone: --resume skips the
# outputs it finished.
#SBATCH --job-name=msdenoise
#SBATCH --cpus-per-task=4
#SBATCH --mem=2G
set -euo pipefail
die() { echo "slurm_shards.sh: error: $*" >&2; exit 2; }
[ $# -ge 3 ] || die "usage: sbatch --array=1-N $0 TILES OUT plan.json [OPTIONS...]"
tiles="$1" out="$2" plan="$3"; shift 3
i="${SLURM_ARRAY_TASK_ID:?not in a Slurm job array (sbatch --array=1-N)}"
n="${SLURM_ARRAY_TASK_COUNT:?not in a Slurm job array (sbatch --array=1-N)}"
threads="${SLURM_CPUS_PER_TASK:-}"
exec "${MSDENOISE:-msdenoise}" denoise -q "$tiles" --out-dir "$out" --plan "$plan" \
    --shard "$i/$n" --resume ${threads:+--threads "$threads"} "$@"
