#!/bin/bash
# The whole-machine robustness study on a Slurm cluster: the runs as a job array of SHARDS tasks
# (array.sbatch), then the merge and analysis in a job that depends on the array. Run from the
# workspace root on the login node:
#   R=50 SAMPLES=200 SHARDS=32 WORK=/scratch/$USER/robustness bash scenarios/robustness/slurm/submit.sh
# The merged results in $WORK/results are those of one process
# (`cargo xtask robustness --r R --samples SAMPLES --seed SEED`) bit for bit, but for `timing`.
# WAIT=1 waits for the merge job to end (sbatch --wait) and fails if it failed. XTASK names a
# built binary (default: built here, once, so that the tasks do not compete for cargo's lock).
set -euo pipefail

R="${R:-50}"
SAMPLES="${SAMPLES:-200}"
SEED="${SEED:-42}"
SHARDS="${SHARDS:-16}"
WORK="${WORK:-robustness-study}"
PROBLEM="${PROBLEM:-scenarios/robustness/machine.ron}"
PARTITION="${PARTITION:-}"
if [ -z "${XTASK:-}" ]; then
    cargo build --release --quiet -p xtask
    XTASK=target/release/xtask
fi
export WORK SHARDS XTASK PROBLEM R SAMPLES SEED

mkdir -p "$WORK/shards" "$WORK/logs"
rm -rf "$WORK/shards"/* "$WORK/results"
extra=()
[ -n "$PARTITION" ] && extra+=(--partition="$PARTITION")

array=$(sbatch --parsable "${extra[@]}" --array=0-$((SHARDS - 1)) --export=ALL \
    --output="$WORK/logs/shard_%a.out" scenarios/robustness/slurm/array.sbatch)
shards=$(for i in $(seq 0 $((SHARDS - 1))); do printf ' %s/shards/%03d' "$WORK" "$i"; done)
merge=(sbatch --parsable "${extra[@]}" --dependency=afterok:"$array" --export=ALL
    --job-name=robustness-merge --output="$WORK/logs/merge.out"
    --wrap "$XTASK robustness --problem $PROBLEM --r $R --samples $SAMPLES --seed $SEED --merge$shards --out $WORK/results")
if [ "${WAIT:-0}" = 1 ]; then
    echo "submitted: array job $array (r = $R, $SAMPLES samples in $SHARDS shards); waiting for the merge"
    "${merge[@]}" --wait >/dev/null || {
        echo "the merge job failed or was cancelled; logs in $WORK/logs" >&2
        tail -n 3 "$WORK"/logs/*.out >&2 || true
        exit 1
    }
    echo "merged: $WORK/results"
else
    job=$("${merge[@]}")
    echo "submitted: array job $array (r = $R, $SAMPLES samples in $SHARDS shards), then merge job $job; results in $WORK/results"
fi
