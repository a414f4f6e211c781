#!/usr/bin/env bash
# A real SLURM run of one experiment stage, end to end, on a single-node cluster started here
# (issue 26, "Test it for real"). In order:
#   1. installs Debian's slurmctld, slurmd, slurm-client and munge if they are missing (the CI
#      machine is Debian 12, root, no systemd: the daemons are started by hand below);
#   2. starts munged, slurmctld and slurmd with a slurm.conf in a temp dir, and waits until
#      the node is idle;
#   3. `experiment slurm --shards 4 --submit` runs the smoke profile of `table locomotion`
#      (reduced to its hopper column) as a 4-task job array writing into one shared cache;
#   4. assembles: the same stage without --shard must compute 0 cells;
#   5. runs the same stage in one process with a fresh cache and checks that it writes
#      byte-identical tables.
# On exit, pass or fail, the job is cancelled if still queued, the daemons this script started
# are stopped by their PIDs and the temp dir is removed. Takes well under a minute once
# installed; SHARDS=N changes the number of array tasks, EXPERIMENT=PATH the binary tested.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROOT="$PWD"
SHARDS="${SHARDS:-4}"
START="$EPOCHREALTIME"

# ---------------------------------------------------------------------------------------------
# 1. Install SLURM and munge (≈ 10 s) unless they are there.
missing=""
for cmd in sbatch squeue sinfo scontrol scancel munge unmunge; do
  command -v "$cmd" >/dev/null || missing+=" $cmd"
done
for daemon in /usr/sbin/slurmctld /usr/sbin/slurmd /usr/sbin/munged; do
  [[ -x "$daemon" ]] || missing+=" $daemon"
done
if [[ -n "$missing" ]]; then
  echo "== installing slurmctld slurmd slurm-client munge (missing:$missing)"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    slurmctld slurmd slurm-client munge >/dev/null
fi

# The binary under test: EXPERIMENT=path, or this checkout's release build (building it is a
# no-op in CI, where an earlier step built it).
if [[ -z "${EXPERIMENT:-}" ]]; then
  cargo build --release --locked --bin experiment --quiet
  EXPERIMENT="$ROOT/target/release/experiment"
fi

# ---------------------------------------------------------------------------------------------
# Everything this run writes lives in one temp dir: the cluster's config, state and logs, the
# reduced configs, both caches and both output dirs.
WORK="$(mktemp -d /tmp/feint-slurm.XXXXXX)"
LOGS="$WORK/log"
mkdir -p "$LOGS"
JOB_ID=""
STARTED=() # "name pid" of every daemon this script started, in start order

# alive PID: the process exists and is not a zombie (a daemon that died as our child stays
# a zombie until waited for, and `kill -0` would still succeed on it).
alive() {
  local stat
  stat="$(ps -o stat= -p "$1" 2>/dev/null)" && [[ "$stat" != Z* ]]
}

# The daemons' logs (a daemon's .stderr only when its log file is empty: under -D it repeats
# the log there), and munged's. On a fresh state dir, "Could not open ... state file" and the
# mpi/pmix errors are normal; the cause of a failure is usually near the end.
show_logs() {
  local f
  if [[ -n "${SLURM_CONF:-}" ]]; then
    echo "---- sinfo -R (nodes down or drained, and why)"
    timeout 5 sinfo -R 2>&1
  fi >&2
  for f in "$LOGS"/* /var/log/munge/munged.log; do
    [[ -s "$f" ]] || continue
    [[ "$f" == *.stderr && -s "${f%.stderr}.log" ]] && continue
    local n=40
    [[ "$f" == */munged.log ]] && n=10 # shared by every munged run on the machine
    echo "---- $f (last $n lines)"
    tail -n "$n" "$f"
  done >&2
}

die() {
  echo "FAIL: $*" >&2
  show_logs
  exit 1
}

cleanup() {
  local rc=$? i name pid
  set +e
  # A job still queued or running (the script failed while waiting) is cancelled first, so
  # that no task outlives the cluster or writes into the removed temp dir.
  if [[ -n "$JOB_ID" && -n "$(squeue -h -j "$JOB_ID" 2>/dev/null)" ]]; then
    echo "== cancelling job $JOB_ID"
    scancel "$JOB_ID"
    for _ in $(seq 50); do
      [[ -z "$(squeue -h -j "$JOB_ID" 2>/dev/null)" ]] && break
      sleep 0.2
    done
  fi
  # Newest first: slurmd, slurmctld, then munged, which both authenticate through.
  for ((i = ${#STARTED[@]} - 1; i >= 0; i--)); do
    read -r name pid <<<"${STARTED[i]}"
    kill -TERM "$pid" 2>/dev/null || continue
    for _ in $(seq 50); do
      alive "$pid" || break
      sleep 0.1
    done
    if alive "$pid"; then
      echo "$name (pid $pid) still running 5 s after SIGTERM: sending SIGKILL" >&2
      kill -KILL "$pid"
    fi
  done
  rm -rf "$WORK"
  exit "$rc"
}
trap cleanup EXIT
# Ctrl-C or a CI timeout's SIGTERM leave through `exit`, so the EXIT trap still cleans up.
trap 'exit 130' INT
trap 'exit 143' TERM
# Any other failing command (set -e) is named, rather than ending the script silently.
trap 'echo "FAIL: line $LINENO: \`$BASH_COMMAND\` exited with status $?" >&2' ERR

# seconds_since T: wall seconds from T (an $EPOCHREALTIME) to now, to 0.1 s.
seconds_since() { awk -v t0="$1" -v t1="$EPOCHREALTIME" 'BEGIN { printf "%.1f", t1 - t0 }'; }

# wait_until SECONDS WHAT COMMAND...: runs COMMAND every 0.2 s until it succeeds. Fails with
# the daemons' logs after SECONDS, or at once if a daemon this script started has died.
wait_until() {
  local limit="$1" what="$2" entry name pid
  shift 2
  local deadline=$((SECONDS + limit))
  until "$@"; do
    for entry in "${STARTED[@]}"; do
      read -r name pid <<<"$entry"
      alive "$pid" || die "$name (pid $pid) exited while waiting for $what"
    done
    ((SECONDS < deadline)) || die "timed out after ${limit} s waiting for $what"
    sleep 0.2
  done
}

# ---------------------------------------------------------------------------------------------
# 2. The cluster.
echo "== starting a single-node cluster in $WORK"
CLUSTER_START="$EPOCHREALTIME"

# munge authenticates every message between the SLURM commands and daemons. A munged that is
# already answering (a machine that runs one) is used as it is and left running.
munge_works() { munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; }
if munge_works; then
  echo "munged: already running, using it"
else
  if [[ ! -s /etc/munge/munge.key ]]; then
    mungekey --create --keyfile=/etc/munge/munge.key
  fi
  # munged refuses a key that others can read or that it does not own.
  chown munge:munge /etc/munge/munge.key
  chmod 0400 /etc/munge/munge.key
  # /run/munge (socket and pid file) is normally made by systemd's tmpfiles, absent here.
  mkdir -p /run/munge
  chown munge:munge /run/munge
  rm -f /run/munge/munged.pid
  # munged forks into the background and writes its PID to /run/munge/munged.pid.
  runuser -u munge -- /usr/sbin/munged || die "munged did not start"
  wait_until 10 "munged's pid file" test -s /run/munge/munged.pid
  STARTED+=("munged $(cat /run/munge/munged.pid)")
  wait_until 10 "munged to answer (munge -n | unmunge)" munge_works
  echo "munged: pid ${STARTED[-1]#* }"
fi

# The node is the machine itself, named `localhost` (its hostname is not), with its cores and
# a little less memory than it has, so that slurmd does not find it smaller than configured
# and drain it. Jobs run as root (SlurmUser=root); without cgroups and accounting, processes
# are tracked by parentage (proctrack/linuxproc) and tasks are not bound to cores.
CPUS="$(nproc)"
MEM_MB="$(free -m | awk '/^Mem:/ { print int($2 * 0.9) }')"
mkdir -p "$WORK"/{state,spool,run}
cat >"$WORK/slurm.conf" <<EOF
ClusterName=feint-ci
SlurmctldHost=localhost
SlurmUser=root
AuthType=auth/munge
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
# No mail is sent from here (the default /bin/mail is absent and slurmctld logs an error).
MailProg=/bin/true
# Schedule as soon as a job is submitted or a task ends (the defaults batch the scheduler
# every few seconds: array waves ≈ 3 s apart instead of ≈ 1 s).
SchedulerParameters=batch_sched_delay=0,sched_min_interval=0
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/run/slurmctld.pid
SlurmdPidFile=$WORK/run/slurmd.pid
SlurmctldLogFile=$LOGS/slurmctld.log
SlurmdLogFile=$LOGS/slurmd.log
NodeName=localhost CPUs=$CPUS Sockets=1 CoresPerSocket=$CPUS ThreadsPerCore=1 RealMemory=$MEM_MB State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
EOF
# Every SLURM command and daemon below, and the job's tasks, read this config.
export SLURM_CONF="$WORK/slurm.conf"
echo "$(sbatch --version), $CPUS CPUs, ${MEM_MB} MB"

# -D keeps each daemon in the foreground, so `$!` is its PID; it logs to the files named in
# slurm.conf, and whatever it prints before opening them goes to the .stderr files.
# -i: start without state files (there are none yet) instead of failing on them.
/usr/sbin/slurmctld -D -i >"$LOGS/slurmctld.stderr" 2>&1 &
STARTED+=("slurmctld $!")
ctld_up() { scontrol ping 2>/dev/null | grep -q "is UP"; }
wait_until 20 "slurmctld to answer (scontrol ping)" ctld_up
/usr/sbin/slurmd -D -N localhost >"$LOGS/slurmd.stderr" 2>&1 &
STARTED+=("slurmd $!")
node_idle() { [[ "$(sinfo -h -n localhost -o %t 2>/dev/null)" == idle ]]; }
wait_until 30 "node localhost to be idle (sinfo)" node_idle
echo "cluster up after $(seconds_since "$CLUSTER_START") s: $(sinfo -h -o '%P %D node(s) %t, %c CPUs, %m MB')"

# ---------------------------------------------------------------------------------------------
# 3. The stage, as a job array. A copy of the configs with `locomotion.ron` reduced to its
# hopper column keeps the smoke profile of `table locomotion` to a handful of cells (one per
# attack row) against the committed zoo (`experiments/zoo`, the default --zoo).
CONFIGS="$WORK/configs"
mkdir -p "$CONFIGS"
cp experiments/configs/*.ron "$CONFIGS/"
sed -i '/^ *(env: "\(walker2d\|halfcheetah\|ant\)",/d' "$CONFIGS/locomotion.ron"
columns="$(grep -c '^ *(env: "' "$CONFIGS/locomotion.ron" || true)"
if [[ "$columns" != 1 ]] || ! grep -q '^ *(env: "hopper",' "$CONFIGS/locomotion.ron"; then
  die "reducing $CONFIGS/locomotion.ron to its hopper column left $columns columns: has the file's format changed?"
fi
STAGE=(table locomotion)
# The flags every run below shares; each run adds its own --cache and --out.
COMMON=(--profile smoke --configs "$CONFIGS")
SHARED_CACHE="$WORK/cache-shared"

echo "== experiment slurm --shards $SHARDS --submit: ${STAGE[*]} (smoke, hopper column)"
# One core per task (and so one worker thread each): the 2-core node runs two tasks at a
# time. The script, and the task outputs it names, go to the temp dir rather than target/.
ARRAY_START="$EPOCHREALTIME"
submitted="$("$EXPERIMENT" "${COMMON[@]}" --cache "$SHARED_CACHE" --out "$WORK/out-shards" \
  slurm --shards "$SHARDS" --submit --partition debug --cpus-per-task 1 --time 00:10:00 \
  --script "$WORK/experiment.sbatch" -- "${STAGE[@]}")" ||
  die "experiment slurm --submit failed (its error is above; its stdout: $submitted)"
echo "$submitted"
JOB_ID="$(sed -n 's/^job_id=//p' <<<"$submitted")"
[[ "$JOB_ID" =~ ^[0-9]+$ ]] || die "experiment slurm --submit printed no job_id=<number> line"

# sacct needs slurmdbd (not installed) and `sbatch --wait` polls slowly: the job is done when
# squeue no longer lists any of its tasks (an squeue that fails counts as not done; a dead
# controller is caught by wait_until).
job_gone() {
  local q
  q="$(squeue -h -j "$JOB_ID")" && [[ -z "$q" ]]
}
wait_until 150 "job $JOB_ID to leave the queue (squeue -h -j $JOB_ID)" job_gone
ARRAY_WALL="$(seconds_since "$ARRAY_START")"

# The tasks' states and output files come from the controller, which keeps finished jobs for
# MinJobAge (300 s by default): `scontrol show job -o` prints one line per task, sorted here
# by task id. Each task's stdout and stderr (whatever paths the generated script chose) are
# copied to $WORK/tasks/<id>.log, which the checks below read.
field() { sed -n "s/.* $1=\([^ ]*\).*/\1/p" <<<"$2"; }
mapfile -t tasks < <(scontrol show job -o "$JOB_ID" |
  sed -n 's/.* ArrayTaskId=\([0-9]*\) .*/\1 &/p' | sort -n | cut -d' ' -f2-)
mkdir -p "$WORK/tasks"
failed=0
task_logs=()
for t in "${tasks[@]}"; do
  id="$(field ArrayTaskId "$t")" state="$(field JobState "$t")" code="$(field ExitCode "$t")"
  out="$(field StdOut "$t")" err="$(field StdErr "$t")"
  log="$WORK/tasks/$id.log"
  task_logs+=("$log")
  {
    cat "$out" 2>/dev/null || echo "(no stdout file $out)"
    [[ "$err" == "$out" ]] || cat "$err" 2>/dev/null || echo "(no stderr file $err)"
  } >"$log"
  if [[ "$state" != COMPLETED || "$code" != 0:0 ]] || ! grep -q '^reproduction report: ' "$log"; then
    echo "task $id: state $state, exit code $code$(grep -q '^reproduction report: ' "$log" || echo ', no reproduction report')" >&2
    failed=1
  fi
done
if ((failed)) || [[ "${#tasks[@]}" != "$SHARDS" ]]; then
  for log in "${task_logs[@]}"; do
    echo "---- $log"
    cat "$log"
  done >&2
  die "job $JOB_ID: ${#tasks[@]} tasks for $SHARDS shards, or a task failed (their outputs above)"
fi

# A shard computes into the cache only: the tables come from the assembling run.
shard_outputs=""
[[ ! -d "$WORK/out-shards" ]] || shard_outputs="$(find "$WORK/out-shards" -type f | head -n 5)"
[[ -z "$shard_outputs" ]] || die "the --shard tasks wrote outputs (they should write only the cache): $shard_outputs"

# report_field FILE WHAT: from the run's `reproduction report: <n> cells, <h> from the cache,
# <c> computed, ...` line, n (WHAT=cells) or c (WHAT=computed).
report_field() {
  local line
  line="$(grep -h -m1 '^reproduction report: [0-9]* cells, ' "$1")" ||
    die "no 'reproduction report: <n> cells, ...' line in $1"
  case "$2" in
    cells) sed 's/^reproduction report: \([0-9]*\) cells, .*/\1/' <<<"$line" ;;
    computed) sed 's/^reproduction report: [0-9]* cells, [0-9]* from the cache, \([0-9]*\) computed.*/\1/' <<<"$line" ;;
  esac
}
per_task=()
tasks_computed=0
for i in "${!task_logs[@]}"; do
  log="${task_logs[i]}"
  echo "task $i: $(grep -h -m1 '^reproduction report: [0-9]* cells, ' "$log")"
  c="$(report_field "$log" computed)"
  per_task+=("$c")
  tasks_computed=$((tasks_computed + c))
done

# ---------------------------------------------------------------------------------------------
# 4. Assemble: the same stage without --shard, on the shared cache, must find every cell there.
echo "== assembling: ${STAGE[*]} without --shard on the shared cache"
"$EXPERIMENT" "${COMMON[@]}" --cache "$SHARED_CACHE" --out "$WORK/out-assembled" "${STAGE[@]}" \
  >"$LOGS/assemble.stdout" 2>"$LOGS/assemble.stderr" || die "the assembling run failed"
grep '^reproduction report: ' "$LOGS/assemble.stderr"
assembled_computed="$(report_field "$LOGS/assemble.stderr" computed)"
assembled_cells="$(report_field "$LOGS/assemble.stderr" cells)"
[[ "$assembled_computed" == 0 ]] ||
  die "assembling computed $assembled_computed of $assembled_cells cells: the array's tasks left them out of the shared cache"

# ---------------------------------------------------------------------------------------------
# 5. The same stage in one process with a fresh cache: the reference the array must match.
echo "== single process: ${STAGE[*]} with a fresh cache"
"$EXPERIMENT" "${COMMON[@]}" --cache "$WORK/cache-single" --out "$WORK/out-single" "${STAGE[@]}" \
  >"$LOGS/single.stdout" 2>"$LOGS/single.stderr" || die "the single-process run failed"
grep '^reproduction report: ' "$LOGS/single.stderr"
single_cells="$(report_field "$LOGS/single.stderr" cells)"
((single_cells > 0)) || die "the single-process run had no cells"
# Every cell is computed by exactly one task (the shards split the plan), so together the
# tasks computed what the single process did.
[[ "$tasks_computed" == "$single_cells" ]] ||
  die "the $SHARDS tasks computed $tasks_computed cells (${per_task[*]}), the single process $single_cells"

# Same files, byte for byte.
list_files() { (cd "$1" && find . -type f | sort); }
if ! diff <(list_files "$WORK/out-assembled") <(list_files "$WORK/out-single") >"$LOGS/file-lists.diff"; then
  cat "$LOGS/file-lists.diff" >&2
  die "the assembled and single-process runs wrote different files (< assembled, > single)"
fi
mapfile -t files < <(list_files "$WORK/out-single")
((${#files[@]} > 0)) || die "the single-process run wrote no files under $WORK/out-single"
for f in "${files[@]}"; do
  cmp "$WORK/out-assembled/$f" "$WORK/out-single/$f" ||
    die "${f#./} differs between the assembled run and the single-process run"
done

echo "== summary"
echo "shards:          $SHARDS (job $JOB_ID; cells computed by tasks 0..$((SHARDS - 1)): ${per_task[*]})"
echo "array wall time: $ARRAY_WALL s (from sbatch to the last task leaving the queue)"
echo "assembled:       $assembled_cells cells, $assembled_computed computed"
echo "byte-identical:  yes, ${#files[@]} files match the single-process run (${files[*]#./})"
echo "total:           $(seconds_since "$START") s (installing included, if it ran)"
