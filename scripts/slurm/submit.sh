#!/usr/bin/env bash
# Submits a hashbeam render split over a Slurm job array, plus the merge job that runs
# once every array task has succeeded (--dependency=afterok:<array job id>).
#
#   scripts/slurm/submit.sh --tasks T --passes N --out DIR [options] SCENE [-- RENDER_ARGS...]
#   scripts/slurm/submit.sh --rerun DIR --array LIST [--sbatch-arg ARG]...
#
# Array task k (0-based) renders passes [floor(k*N/T), floor((k+1)*N/T)) of the N-pass
# schedule into DIR/part-k.exr (samples per pixel with --integrator path); the merge job
# writes DIR/final.exr. The render is described once, in DIR/job.env, which both job
# scripts read; `--rerun DIR --array 3,5` resubmits tasks 3 and 5 of that render with a
# new merge job depending on them. Logs: DIR/logs/.
#
# Options:
#   --tasks T            array tasks (T <= N)
#   --passes N           passes of the schedule (photon, reverse) or samples per pixel
#                        (path; --spp N is the same option)
#   --integrator NAME    photon (default), reverse or path
#   --out DIR            output folder (created; it must be on a file system the nodes share)
#   --hashbeam PATH      the hashbeam binary (default: target/release/hashbeam of this
#                        checkout, else `hashbeam` on PATH)
#   --cpus-per-task C    CPUs of each array task (the render uses that many threads)
#   --time-limit T       time limit of each array task (sbatch --time, e.g. 01:30:00)
#   --sbatch-arg ARG     passed to both sbatch calls, e.g. --sbatch-arg=--partition=long
#                        (repeatable)
# Prints the two job ids: "array <id>" and "merge <id>".
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
usage() { sed -n '2,/^set -euo/p' "${BASH_SOURCE[0]}" | sed '$d; s/^# \{0,1\}//' >&2; exit 2; }
die() { echo "submit.sh: $*" >&2; exit 2; }

tasks="" total="" integrator=photon out="" bin="" cpus="" limit="" rerun="" array=""
sbatch_args=() render_args=() scene=""
while (($# > 0)); do
  case $1 in
    --tasks) tasks=${2:?}; shift 2 ;;
    --passes | --spp) total=${2:?}; shift 2 ;;
    --integrator) integrator=${2:?}; shift 2 ;;
    --out) out=${2:?}; shift 2 ;;
    --hashbeam) bin=${2:?}; shift 2 ;;
    --cpus-per-task) cpus=${2:?}; shift 2 ;;
    --time-limit) limit=${2:?}; shift 2 ;;
    --sbatch-arg) sbatch_args+=("${2:?}"); shift 2 ;;
    --sbatch-arg=*) sbatch_args+=("${1#--sbatch-arg=}"); shift ;;
    --rerun) rerun=${2:?}; shift 2 ;;
    --array) array=${2:?}; shift 2 ;;
    -h | --help) usage ;;
    --) shift; render_args=("$@"); break ;;
    -*) die "unknown option $1 (see --help)" ;;
    *) [[ -z $scene ]] || die "one scene only, found $scene and $1"; scene=$1; shift ;;
  esac
done
command -v sbatch >/dev/null || die "sbatch not found: run this on a Slurm login node"

if [[ -n $rerun ]]; then
  [[ -n $array ]] || die "--rerun DIR needs --array LIST (the array tasks to run again, e.g. 3,5)"
  env_file=$(cd "$rerun" && pwd)/job.env
  [[ -f $env_file ]] || die "$env_file not found: not a folder written by submit.sh"
  # shellcheck source=/dev/null
  source "$env_file"
  out=$HASHBEAM_OUT
else
  [[ -n $scene ]] || die "no scene given (see --help)"
  [[ -f $scene ]] || die "scene $scene not found"
  [[ $tasks =~ ^[1-9][0-9]*$ ]] || die "--tasks must be a positive integer, found '${tasks}'"
  [[ $total =~ ^[1-9][0-9]*$ ]] || die "--passes must be a positive integer, found '${total}'"
  ((tasks <= total)) || die "--tasks $tasks is more than the $total passes: some tasks would have nothing to do"
  case $integrator in photon | reverse | path) ;; *) die "--integrator must be photon, reverse or path, found '$integrator'" ;; esac
  [[ -n $out ]] || die "--out DIR is required"
  if [[ -z $bin ]]; then
    if [[ -x $here/../../target/release/hashbeam ]]; then bin=$here/../../target/release/hashbeam
    else bin=$(command -v hashbeam) || die "no hashbeam binary: build it (cargo build --release) or pass --hashbeam PATH"; fi
  fi
  [[ -x $bin ]] || die "--hashbeam $bin is not an executable"
  mkdir -p "$out/logs"
  out=$(cd "$out" && pwd)
  env_file=$out/job.env
  {
    echo "# hashbeam render split over a Slurm job array (written by scripts/slurm/submit.sh)"
    printf 'HASHBEAM_BIN=%q\n' "$(cd "$(dirname "$bin")" && pwd)/$(basename "$bin")"
    printf 'HASHBEAM_SCENE=%q\n' "$(cd "$(dirname "$scene")" && pwd)/$(basename "$scene")"
    printf 'HASHBEAM_INTEGRATOR=%q\n' "$integrator"
    printf 'HASHBEAM_TOTAL=%q\n' "$total"
    printf 'HASHBEAM_TASKS=%q\n' "$tasks"
    printf 'HASHBEAM_OUT=%q\n' "$out"
    printf 'HASHBEAM_RENDER_ARGS=('
    for a in "${render_args[@]}"; do printf ' %q' "$a"; done
    printf ' )\n'
  } >"$env_file"
  array=0-$((tasks - 1))
fi

# The array tasks' CPU count and time limit are theirs alone, not the merge job's.
task_args=()
[[ -z $cpus ]] || task_args+=(--cpus-per-task="$cpus")
[[ -z $limit ]] || task_args+=(--time="$limit")
[[ $env_file != *,* ]] || die "the output folder $out has a comma in its path, which sbatch --export cannot pass"
# shellcheck disable=SC2054 # the commas belong to sbatch's --export list
common=(--parsable --chdir="$out" --export=ALL,HASHBEAM_JOB_ENV="$env_file")
array_id=$(sbatch "${common[@]}" --array="$array" --output="$out/logs/render-%A_%a.out" \
  "${sbatch_args[@]}" "${task_args[@]}" "$here/render.sbatch")
array_id=${array_id%%;*}
merge_id=$(sbatch "${common[@]}" --dependency=afterok:"$array_id" --kill-on-invalid-dep=yes \
  --output="$out/logs/merge-%j.out" "${sbatch_args[@]}" "$here/merge.sbatch")
merge_id=${merge_id%%;*}
echo "array $array_id"
echo "merge $merge_id"
