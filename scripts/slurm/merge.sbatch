#!/usr/bin/env bash
# Merge job of a hashbeam render split over a Slurm job array: submit.sh submits it with
# --dependency=afterok:<array job>, so it starts once every array task has succeeded,
# checks that each task's part is there and runs `hashbeam merge` into $OUT/final.exr
# (plus its PNG preview). It reads the job file $OUT/job.env (HASHBEAM_JOB_ENV).
#SBATCH --job-name=hashbeam-merge
#SBATCH --ntasks=1
set -euo pipefail

: "${HASHBEAM_JOB_ENV:?set by submit.sh: the job file OUT/job.env}"
# shellcheck source=/dev/null
source "$HASHBEAM_JOB_ENV"

parts=()
missing=()
for ((k = 0; k < HASHBEAM_TASKS; k++)); do
  a=$((k * HASHBEAM_TOTAL / HASHBEAM_TASKS))
  b=$(((k + 1) * HASHBEAM_TOTAL / HASHBEAM_TASKS))
  ((a == b)) && continue
  if [[ -f $HASHBEAM_OUT/part-$k.exr ]]; then
    parts+=("$HASHBEAM_OUT/part-$k.exr")
  else
    missing+=("$k")
  fi
done
if ((${#missing[@]} > 0)); then
  list=$(IFS=,; echo "${missing[*]}")
  echo "missing parts of array tasks $list in $HASHBEAM_OUT; re-run them with" >&2
  echo "  scripts/slurm/submit.sh --rerun $HASHBEAM_OUT --array $list" >&2
  exit 1
fi
echo "merging ${#parts[@]} parts into $HASHBEAM_OUT/final.exr"
"$HASHBEAM_BIN" merge "${parts[@]}" -o "$HASHBEAM_OUT/final.exr"
