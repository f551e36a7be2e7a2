#!/bin/bash
# One task of the hydraulic Morris study as a Slurm job array: evaluates shard I/N of
# $WORK/design.csv with the flow-controlled step-test model (rise time [s], RMSE [m]) and writes
# $WORK/shards/outputs_III.csv. Submitted by submit.sh (which sets --array=0-(N-1)); run from
# the workspace root. Without Slurm, the same script runs a shard by hand:
#   SLURM_ARRAY_TASK_ID=3 SLURM_ARRAY_TASK_COUNT=16 WORK=morris-study bash array.sbatch
#SBATCH --job-name=morris-shard
#SBATCH --cpus-per-task=4
#SBATCH --mem-per-cpu=200M
#SBATCH --time=00:15:00
set -euo pipefail

I="${SLURM_ARRAY_TASK_ID:?not an array task: submit with sbatch --array=0-(N-1), or set it by hand}"
# The shard count: SHARDS if given, else the size of the array (which must be 0..N-1).
SHARDS="${SHARDS:-${SLURM_ARRAY_TASK_COUNT:?set SHARDS or SLURM_ARRAY_TASK_COUNT}}"
WORK="${WORK:-morris-study}"
XTASK="${XTASK:-target/release/xtask}"
PROBLEM="${PROBLEM:-scenarios/morris/thesis_table_3_1.ron}"
PARAMS="${PARAMS:-scenarios/hydraulics/step_test.ron}"
# One rayon worker per allotted core (results do not depend on the thread count).
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"

mkdir -p "$WORK/shards"
# Zero-padded, so that a shell glob lists the shards in order for `morris analyze`.
out="$(printf '%s/shards/outputs_%03d.csv' "$WORK" "$I")"
"$XTASK" morris run --design "$WORK/design.csv" --shard "$I/$SHARDS" \
    --problem "$PROBLEM" --params "$PARAMS" --out "$out"
# `morris run` writes the shard as outputs_III.partial.csv and renames it only when complete,
# so a killed task never leaves a short shard behind (and a glob of *_???.csv never sees one).
