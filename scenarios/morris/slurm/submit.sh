#!/bin/bash
# The hydraulic Morris study on a Slurm cluster: draw the design, evaluate it as a job array of
# SHARDS tasks (array.sbatch), then analyse the stacked outputs in a dependent job. Run from the
# workspace root on the login node:
#   R=2000 SHARDS=32 WORK=/scratch/$USER/morris bash scenarios/morris/slurm/submit.sh
# The design and the stacked outputs are those of `cargo xtask morris --r R --seed SEED`, bit for
# bit; the indices in $WORK/results/morris.json (same bootstrap seed) agree with its morris.json
# to the last digit or two (the analysis of files reads the steps back from the design's
# physical values). The figures and the effects and convergence CSV are written beside it.
set -euo pipefail

R="${R:-200}"
SEED="${SEED:-42}"
SHARDS="${SHARDS:-16}"
WORK="${WORK:-morris-study}"
XTASK="${XTASK:-target/release/xtask}"
PROBLEM="${PROBLEM:-scenarios/morris/thesis_table_3_1.ron}"
PARAMS="${PARAMS:-scenarios/hydraulics/step_test.ron}"
export WORK SHARDS XTASK PROBLEM PARAMS

# Build once here, so that the array tasks do not compete for cargo's lock.
cargo build --release --quiet -p xtask
mkdir -p "$WORK/shards" "$WORK/logs" "$WORK/results"
"$XTASK" morris sample --problem "$PROBLEM" --r "$R" --seed "$SEED" --out "$WORK/design.csv"

array=$(sbatch --parsable --array=0-$((SHARDS - 1)) --export=ALL \
    --output="$WORK/logs/shard_%a.out" scenarios/morris/slurm/array.sbatch)
sbatch --dependency=afterok:"$array" --export=ALL --job-name=morris-analyze \
    --output="$WORK/logs/analyze.out" --wrap \
    "$XTASK morris analyze --problem $PROBLEM --design $WORK/design.csv \
        --outputs $WORK/shards/outputs_*.csv --seed $SEED --plots $WORK/results"
echo "submitted: array job $array (r = $R trajectories in $SHARDS shards), then the analysis; results in $WORK/results"
