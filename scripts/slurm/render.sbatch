#!/usr/bin/env bash
# Array task k of a hashbeam render split over a Slurm job array: renders its share of
# the N passes (photon, reverse) or N samples per pixel (path) with --pass-range /
# --spp-range and writes $OUT/part-k.exr. Submit it through scripts/slurm/submit.sh,
# which writes the job file $OUT/job.env this script reads (HASHBEAM_JOB_ENV).
#
# Shares: with T tasks (HASHBEAM_TASKS, which submit.sh sets; it is not taken from
# SLURM_ARRAY_TASK_COUNT so that re-running one task with --array=k keeps its share),
# task k gets [floor(k*N/T), floor((k+1)*N/T)): the shares are disjoint, cover 0..N
# exactly and differ in size by at most one.
#SBATCH --job-name=hashbeam-render
#SBATCH --ntasks=1
set -euo pipefail

: "${HASHBEAM_JOB_ENV:?set by submit.sh: the job file OUT/job.env}"
# shellcheck source=/dev/null
source "$HASHBEAM_JOB_ENV"

k=${SLURM_ARRAY_TASK_ID:?not an array task (submit with --array=0-$((HASHBEAM_TASKS - 1)))}
if ((k < 0 || k >= HASHBEAM_TASKS)); then
  echo "array task $k is outside 0..$((HASHBEAM_TASKS - 1)) (the render has $HASHBEAM_TASKS tasks)" >&2
  exit 2
fi
a=$((k * HASHBEAM_TOTAL / HASHBEAM_TASKS))
b=$(((k + 1) * HASHBEAM_TOTAL / HASHBEAM_TASKS))
if ((a == b)); then
  echo "task $k of $HASHBEAM_TASKS: empty share of $HASHBEAM_TOTAL, nothing to do"
  exit 0
fi

if [[ $HASHBEAM_INTEGRATOR == path ]]; then
  schedule=(--spp "$HASHBEAM_TOTAL" --spp-range "$a..$b")
else
  schedule=(--passes "$HASHBEAM_TOTAL" --pass-range "$a..$b")
fi
threads=()
if [[ -n ${SLURM_CPUS_PER_TASK:-} ]]; then threads=(--threads "$SLURM_CPUS_PER_TASK"); fi

part="$HASHBEAM_OUT/part-$k.exr"
echo "task $k of $HASHBEAM_TASKS on $(hostname): range $a..$b of $HASHBEAM_TOTAL -> $part"
start=$SECONDS
"$HASHBEAM_BIN" render "$HASHBEAM_SCENE" --integrator "$HASHBEAM_INTEGRATOR" \
  "${schedule[@]}" "${threads[@]}" "${HASHBEAM_RENDER_ARGS[@]}" -o "$part"
echo "task $k: range $a..$b done in $((SECONDS - start)) s"
