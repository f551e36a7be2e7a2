#!/bin/bash
# One task of the whole-machine robustness study as a Slurm job array: evaluates shard I/N of
# the study's runs (Morris design, then Monte Carlo samples; the same --problem, --r, --samples
# and --seed draw the same design in every task) and writes $WORK/shards/III/outputs.csv and
# shard.json. Submitted by submit.sh (which sets --array=0-(N-1)); run from the workspace root.
# Without Slurm, the same script runs a shard by hand:
#   SLURM_ARRAY_TASK_ID=3 SLURM_ARRAY_TASK_COUNT=16 WORK=robustness-study bash array.sbatch
#SBATCH --job-name=robustness-shard
#SBATCH --cpus-per-task=1
#SBATCH --time=02:00:00
set -euo pipefail

I="${SLURM_ARRAY_TASK_ID:?not an array task: submit with sbatch --array=0-(N-1), or set it by hand}"
SHARDS="${SHARDS:-${SLURM_ARRAY_TASK_COUNT:?set SHARDS or SLURM_ARRAY_TASK_COUNT}}"
WORK="${WORK:-robustness-study}"
XTASK="${XTASK:-target/release/xtask}"
PROBLEM="${PROBLEM:-scenarios/robustness/machine.ron}"
R="${R:-50}"
SAMPLES="${SAMPLES:-200}"
SEED="${SEED:-42}"
# One rayon worker per allotted core (results do not depend on the thread count).
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"

# Zero-padded, so that a shell glob lists the shards in order (merge accepts any order anyway).
dir="$(printf '%s/shards/%03d' "$WORK" "$I")"
mkdir -p "$dir"
"$XTASK" robustness --problem "$PROBLEM" --r "$R" --samples "$SAMPLES" --seed "$SEED" \
    --shard "$I/$SHARDS" --out "$dir"
# outputs.csv is written as outputs.partial.csv and renamed when complete, so a killed task
# never leaves a short shard behind; --merge refuses a missing one.
