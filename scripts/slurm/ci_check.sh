#!/usr/bin/env bash
# CI check of scripts/slurm against a real Slurm: starts a one-node cluster on this
# machine, renders a small scene as a 2-task job array plus the merge job (submit.sh),
# and checks the merged image against a single-process render of the same passes.
#
#   bash scripts/slurm/ci_check.sh                         # the check (.ci/run runs it)
#   SLURM_CHECK_SELFTEST=1 bash scripts/slurm/ci_check.sh  # the cluster part alone
#
# 1. installs Debian's slurm-wlm and munge if missing, creates the munge key if missing
#    and starts a private munged (its own socket, in a temporary folder);
# 2. writes a minimal slurm.conf (one node, this machine, with the CPUs and memory slurmd
#    detects now; no cgroups, no accounting) and starts slurmctld and slurmd on localhost
#    as root, then waits until sinfo shows the node idle;
# 3. submits the array job (2 tasks) and the merge job with scripts/slurm/submit.sh and
#    waits for both (bounded); re-runs array task 1 alone with `submit.sh --rerun` the
#    way README's "Rendering on a cluster" says, and checks the result again;
# 4. renders the same passes in one process and compares with examples/exr_diff: the
#    largest relative pixel difference must be below 1e-5.
# In the self-test mode (SLURM_CHECK_SELFTEST=1) a stand-in for hashbeam writes one
# text file per array task (its pass range and times) and "merges" them by
# concatenation, so steps 1-3 (daemons, array, dependency, wait, re-run, teardown) are
# shown to work without the render flags; the check is then that the ranges cover 0..N
# exactly, once each, and that the merge started after every task had ended.
#
# The daemons it started are stopped on exit, whatever happened. On a failure or a
# timeout it prints the job states, the job logs and the tails of the daemon logs.
# Needs root (slurmd starts the jobs) or password-less sudo. Environment:
#   SLURM_CHECK_TIMEOUT  seconds to wait for the jobs (default 300)
#   SLURM_CHECK_PORT     slurmctld port; slurmd takes the next one (default 6817)
#   SLURM_CHECK_KEEP=1   keep the temporary folder (it is kept anyway on a failure)
#   HASHBEAM_BIN         the hashbeam binary (default: cargo build --release, target/release)
#   EXR_DIFF_BIN         examples/exr_diff (default: the same build)
set -euo pipefail
export SLURM_CHECK_START=${SLURM_CHECK_START:-$(date +%s)}
elapsed() { echo $(($(date +%s) - SLURM_CHECK_START)); }
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
repo=$(pwd)

selftest=${SLURM_CHECK_SELFTEST:-0}
timeout=${SLURM_CHECK_TIMEOUT:-300}
port=${SLURM_CHECK_PORT:-6817}
say() { echo "slurm check: $*"; }
fail() { echo "slurm check: FAILED: $*" >&2; exit 1; }

# The binaries (not in the self-test): HASHBEAM_BIN and EXR_DIFF_BIN, else a release build.
if [[ $selftest != 1 ]]; then
  if [[ -z ${HASHBEAM_BIN:-} || -z ${EXR_DIFF_BIN:-} ]]; then
    say "building hashbeam and examples/exr_diff (release)"
    cargo build --release --quiet --bin hashbeam --example exr_diff
  fi
  export HASHBEAM_BIN=${HASHBEAM_BIN:-$repo/target/release/hashbeam}
  export EXR_DIFF_BIN=${EXR_DIFF_BIN:-$repo/target/release/examples/exr_diff}
fi
# The cluster part needs root (slurmd starts the jobs; SlurmUser=root): as another user,
# it goes on under `sudo -n` with the binaries built above.
if [[ $(id -u) -ne 0 ]]; then
  sudo -n true 2>/dev/null || fail "needs root or password-less sudo (slurmd runs the jobs as root)"
  exec sudo -n --preserve-env=SLURM_CHECK_START,SLURM_CHECK_SELFTEST,SLURM_CHECK_TIMEOUT,SLURM_CHECK_PORT,SLURM_CHECK_KEEP,HASHBEAM_BIN,EXR_DIFF_BIN \
    bash "$repo/scripts/slurm/ci_check.sh"
fi

# ---- 1. packages and munge --------------------------------------------------------
need=()
for c in slurmctld slurmd sbatch squeue sinfo scontrol scancel; do
  command -v "$c" >/dev/null 2>&1 || { need+=(slurm-wlm); break; }
done
command -v munged >/dev/null 2>&1 || need+=(munge)
if ((${#need[@]} > 0)); then
  say "installing ${need[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >/dev/null
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
say "$(slurmctld -V), munge $(munged -V 2>&1 | awk '{sub("munge-", "", $1); print $1; exit}')"

work=$(mktemp -d /tmp/hashbeam-slurm.XXXXXX)
chmod 0755 "$work"
mkdir -p "$work"/{state,spool,log,munge,out}
chmod 0700 "$work/munge"
ok=0
started=()  # "name pid" of every daemon this script started

stop_daemons() {
  local entry name pid i
  # Jobs first (a slurmstepd outlives slurmd), then the daemons, newest first.
  # (Only on this script's cluster: SLURM_CONF may name another one until it is set below.)
  if [[ ${SLURM_CONF:-} == "$work/slurm.conf" ]] && [[ ${#started[@]} -gt 1 ]]; then
    scancel --quiet --user=root >/dev/null 2>&1 || true
    for ((i = 0; i < 30; i++)); do
      [[ -z $(squeue -h -o %i 2>/dev/null) ]] && break
      sleep 1
    done
  fi
  for ((i = ${#started[@]} - 1; i >= 0; i--)); do
    entry=${started[i]}
    name=${entry% *} pid=${entry#* }
    kill -TERM "$pid" 2>/dev/null || continue
    for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
    if kill -0 "$pid" 2>/dev/null; then
      echo "slurm check: $name ($pid) did not stop on SIGTERM, killing it" >&2
      kill -KILL "$pid" 2>/dev/null || true
    fi
    wait "$pid" 2>/dev/null || true
  done
  for entry in "${started[@]}"; do
    pid=${entry#* }
    if kill -0 "$pid" 2>/dev/null; then echo "slurm check: ${entry% *} ($pid) still running" >&2; ok=0; fi
  done
}

on_exit() {
  local rc=$?
  set +e
  ((rc == 0)) || ok=0
  stop_daemons
  if ((ok == 1)) && [[ ${SLURM_CHECK_KEEP:-0} != 1 ]]; then
    rm -rf "$work"
  else
    echo "slurm check: files kept in $work" >&2
  fi
  echo "slurm check: wall time $(elapsed) s"
  ((ok == 1)) || exit 1
}
trap on_exit EXIT
trap 'exit 130' INT TERM

# `scontrol -o show job` lines as "JOB STATE" (JOB is ARRAYJOB_TASK for array tasks);
# with "full", also the name, the reason and the exit code.
job_states() {
  awk -v full="${1:-}" '{
    delete f
    for (i = 1; i <= NF; i++) { n = index($i, "="); if (n) f[substr($i, 1, n - 1)] = substr($i, n + 1) }
    if (!("JobId" in f)) next
    id = ("ArrayTaskId" in f) ? f["ArrayJobId"] "_" f["ArrayTaskId"] : f["JobId"]
    line = id " " f["JobState"]
    if (full) line = line " name=" f["JobName"] " reason=" f["Reason"] " exit=" f["ExitCode"]
    print line
  }'
}

show_logs() {
  set +e
  echo "---- jobs" >&2
  scontrol -o show job 2>&1 | job_states full >&2
  for f in "$work"/out/logs/*; do
    [[ -f $f ]] || continue
    echo "---- $f (tail)" >&2
    tail -n 20 "$f" >&2
  done
  for f in "$work"/log/{slurmctld,slurmd,munged}.{log,out}; do
    # A daemon's .out repeats its .log; it is shown when the .log is empty.
    [[ -s $f ]] || continue
    [[ $f == *.out && -s ${f%.out}.log ]] && continue
    echo "---- $f (tail)" >&2
    tail -n 30 "$f" >&2
  done
  set -e
}
fail_logs() { show_logs; fail "$@"; }

# The munge key: Debian's package creates one; make it when missing.
if [[ ! -s /etc/munge/munge.key ]]; then
  say "creating /etc/munge/munge.key"
  mkdir -p /etc/munge
  mungekey --create --keyfile=/etc/munge/munge.key
  chown munge:munge /etc/munge/munge.key 2>/dev/null || true
  chmod 0400 /etc/munge/munge.key
fi
# A private munged (as root, with its own copy of the key and its own socket), so that a
# system munged is neither needed nor disturbed.
install -m 0400 /etc/munge/munge.key "$work/munge/munge.key"
munge_socket=$work/munge/munge.socket
munged --foreground --force --socket="$munge_socket" --key-file="$work/munge/munge.key" \
  --pid-file="$work/munge/munged.pid" --seed-file="$work/munge/munged.seed" \
  --log-file="$work/log/munged.log" >"$work/log/munged.out" 2>&1 &
started+=("munged $!")
for _ in $(seq 50); do [[ -S $munge_socket ]] && break; sleep 0.1; done
munge --socket="$munge_socket" -n </dev/null | unmunge --socket="$munge_socket" >/dev/null ||
  fail_logs "munged does not answer on $munge_socket"

# ---- 2. slurm.conf and the daemons ------------------------------------------------
node=$(hostname -s)
# What slurmd detects now (CPUs, sockets, cores, threads, memory), as its config line.
hw=$(slurmd -C | head -n 1)
[[ $hw == NodeName=* ]] || fail "slurmd -C printed '$hw', not a node line"
hw=${hw#NodeName=* }
cpus=$(sed -nE 's/.*CPUs=([0-9]+).*/\1/p' <<<"$hw")
mem=$(sed -nE 's/.*RealMemory=([0-9]+).*/\1/p' <<<"$hw")
say "node $node: $hw (nproc $(nproc))"
for p in "$port" "$((port + 1))"; do
  if (exec 3<>"/dev/tcp/127.0.0.1/$p") 2>/dev/null; then
    fail "port $p is in use (another Slurm?); set SLURM_CHECK_PORT"
  fi
done
export SLURM_CONF=$work/slurm.conf
cat >"$SLURM_CONF" <<EOF
# One-node cluster for scripts/slurm/ci_check.sh: no cgroups, no accounting.
ClusterName=hashbeamci
SlurmctldHost=$node(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$port
SlurmdPort=$((port + 1))
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$munge_socket
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
ReturnToService=2
MinJobAge=600
SlurmdTimeout=60
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/log/slurmctld.log
SlurmdLogFile=$work/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
NodeName=$node NodeAddr=127.0.0.1 NodeHostname=$node $hw State=UNKNOWN
PartitionName=ci Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld -D -i -f "$SLURM_CONF" >"$work/log/slurmctld.out" 2>&1 &
started+=("slurmctld $!")
slurmd -D -f "$SLURM_CONF" -N "$node" >"$work/log/slurmd.out" 2>&1 &
started+=("slurmd $!")
state=""
for _ in $(seq 60); do
  state=$(sinfo -h -N -n "$node" -o %T 2>/dev/null || true)
  [[ $state == idle ]] && break
  for entry in "${started[@]}"; do
    kill -0 "${entry#* }" 2>/dev/null || fail_logs "${entry% *} exited while starting"
  done
  sleep 1
done
[[ $state == idle ]] || fail_logs "node $node is '${state:-not known}' after 60 s, not idle"
say "cluster up: node $node idle, $cpus CPUs, $mem MiB ($(elapsed) s)"

# ---- 3. the array job and the merge job -------------------------------------------
scene=scenes/cornell_fog.json
total=4
render_args=(--resolution 48x48 --photons 20000 --seed 7)
if [[ $selftest == 1 ]]; then
  total=5 # an uneven split: shares 0..2 and 2..5
  bin=$work/fake-hashbeam
  cat >"$bin" <<'EOF'
#!/usr/bin/env bash
# Stand-in for hashbeam (SLURM_CHECK_SELFTEST=1): `render ... --pass-range A..B -o F`
# writes "range A..B job J host H start S end E" to F; `merge F... -o OUT` concatenates
# the parts into OUT, with a line "merge start S".
set -euo pipefail
cmd=$1; shift
case $cmd in
  render)
    range="" out=""
    while (($# > 0)); do
      case $1 in --pass-range | --spp-range) range=$2; shift 2 ;; -o) out=$2; shift 2 ;; *) shift ;; esac
    done
    t0=$(date +%s.%N); sleep 2
    echo "range $range job ${SLURM_ARRAY_JOB_ID:-?}_${SLURM_ARRAY_TASK_ID:-?} host $(hostname) start $t0 end $(date +%s.%N)" >"$out" ;;
  merge)
    parts=() out=""
    while (($# > 0)); do
      case $1 in -o) out=$2; shift 2 ;; *) parts+=("$1"); shift ;; esac
    done
    { echo "merge start $(date +%s.%N)"; cat "${parts[@]}"; } >"$out" ;;
  *) echo "fake-hashbeam: unknown command $cmd" >&2; exit 2 ;;
esac
EOF
  chmod +x "$bin"
  say "self-test mode: a stand-in writes one file per array task, the merge concatenates them"
else
  bin=$HASHBEAM_BIN diff_bin=$EXR_DIFF_BIN
  [[ -x $bin ]] || fail "$bin is not an executable (HASHBEAM_BIN)"
  [[ -x $diff_bin ]] || fail "$diff_bin is not an executable (EXR_DIFF_BIN)"
  "$bin" render --help | grep -q -- '--pass-range' ||
    fail "$bin render has no --pass-range (issue 12's engine work is not in this build); SLURM_CHECK_SELFTEST=1 checks the cluster part alone"
  "$bin" merge --help >/dev/null 2>&1 ||
    fail "$bin has no merge command (issue 12's checkpoint work is not in this build); SLURM_CHECK_SELFTEST=1 checks the cluster part alone"
fi

# Waits until the jobs given end (bounded by $timeout); fails with their states and the
# logs when one did not complete.
wait_jobs() {
  local t0=$SECONDS states bad
  while :; do
    states=$(for j in "$@"; do scontrol -o show job "$j" 2>/dev/null; done | job_states)
    [[ -n $states ]] || fail_logs "scontrol knows none of the jobs $*"
    if ! grep -qE ' (PENDING|RUNNING|CONFIGURING|COMPLETING|SUSPENDED|REQUEUED|RESIZING|STAGE_OUT)$' <<<"$states"; then
      break
    fi
    ((SECONDS - t0 < timeout)) || fail_logs "the jobs $* did not end within $timeout s: $(tr '\n' ' ' <<<"$states")"
    sleep 1
  done
  bad=$(grep -v ' COMPLETED$' <<<"$states" || true)
  [[ -z $bad ]] || fail_logs "jobs did not complete: $(tr '\n' ' ' <<<"$bad")"
  say "jobs $* completed in $((SECONDS - t0)) s: $(awk '{print $2}' <<<"$states" | sort | uniq -c | xargs)"
}

out=$work/out
say "submitting $scene, $total passes, 2 array tasks + merge"
ids=$(scripts/slurm/submit.sh --tasks 2 --passes "$total" --integrator photon --out "$out" \
  --hashbeam "$bin" --cpus-per-task 1 --time-limit 10 "$scene" -- "${render_args[@]}")
array_id=$(awk '$1 == "array" {print $2}' <<<"$ids")
merge_id=$(awk '$1 == "merge" {print $2}' <<<"$ids")
[[ -n $array_id && -n $merge_id ]] || fail "submit.sh printed '$ids', not the two job ids"
dep=$(scontrol -o show job "$merge_id" | sed -nE 's/.*Dependency=([^ ]+).*/\1/p')
say "array job $array_id, merge job $merge_id (dependency ${dep:-none shown})"
wait_jobs "$array_id" "$merge_id"
[[ -f $out/final.exr ]] || fail_logs "the merge job wrote no $out/final.exr"

# The self-test's check: ranges cover 0..N once each, the merge began after the tasks.
check_selftest() {
  local f=$1 merge_start next=0 a b
  merge_start=$(awk '$1 == "merge" {print $3}' "$f")
  while read -r a b; do
    ((a == next)) || fail_logs "$f: a range starts at $a, expected $next: $(cat "$f")"
    next=$b
  done < <(awk '$1 == "range" {split($2, r, "\\.\\."); print r[1], r[2]}' "$f" | sort -n)
  ((next == total)) || fail_logs "$f: the ranges end at $next, expected $total"
  awk -v m="$merge_start" '$1 == "range" && $10 > m {bad = 1} END {exit bad}' "$f" ||
    fail_logs "$f: the merge started before an array task had ended"
  say "$f: $(awk '$1 == "range" {printf "%s%s (%s)", sep, $2, $4; sep = ", "}' "$f"), merged after both"
}
compare() {
  "$diff_bin" "$work/single.exr" "$1" 1e-5 || fail_logs "$1 differs from the single-process render"
}

if [[ $selftest == 1 ]]; then
  check_selftest "$out/final.exr"
else
  say "single-process render of the same $total passes"
  t0=$SECONDS
  "$bin" render "$scene" --integrator photon --passes "$total" "${render_args[@]}" \
    -o "$work/single.exr" >"$work/log/single.out" 2>&1 ||
    { tail -n 20 "$work/log/single.out" >&2; fail "the single-process render failed"; }
  say "single-process render: $((SECONDS - t0)) s; merged image against it:"
  compare "$out/final.exr"
fi

# A failed task re-run alone, as README says: drop task 1's part and re-run it.
rm -f "$out/part-1.exr" "$out/final.exr"
say "re-running array task 1 alone (submit.sh --rerun $out --array 1)"
ids=$(scripts/slurm/submit.sh --rerun "$out" --array 1 --cpus-per-task 1 --time-limit 10)
wait_jobs "$(awk '$1 == "array" {print $2}' <<<"$ids")" "$(awk '$1 == "merge" {print $2}' <<<"$ids")"
[[ -f $out/final.exr ]] || fail_logs "the merge job of the re-run wrote no $out/final.exr"
if [[ $selftest == 1 ]]; then check_selftest "$out/final.exr"; else compare "$out/final.exr"; fi

ok=1
say "passed$([[ $selftest == 1 ]] && echo " (self-test mode: stand-in renderer)")"
