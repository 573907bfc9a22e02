#!/usr/bin/env bash
# A real single-node Slurm cluster on this machine, started and stopped here: munged, slurmctld and
# slurmd from a generated slurm.conf. `quatrace farm slurm --submit` renders 4 frames × 4 bands of
# an animated scene as a job array plus a merge job; each merged frame must equal, byte for byte,
# what one `quatrace render --frames` process writes. A second submission must redo nothing.
#
# Needs root and Debian's slurm-wlm and munge (.ci/run installs them). QUATRACE names the binary
# (default target/release/quatrace); the script prints the wall times of both ways.
set -euo pipefail
cd "$(dirname "$0")/.."
quatrace=$(realpath "${QUATRACE:-target/release/quatrace}")
for tool in slurmctld slurmd munged sbatch squeue scontrol sinfo; do
  command -v "$tool" >/dev/null || {
    echo "slurm.sh: $tool is missing (apt-get install slurm-wlm munge; .ci/run does)" >&2
    exit 1
  }
done

work=$(mktemp -d /tmp/quatrace-slurm.XXXXXX)
chmod 755 "$work"
export SLURM_CONF=$work/slurm.conf
started_munge=
stop() {
  status=$?
  for pidfile in "$work/slurmd.pid" "$work/slurmctld.pid"; do
    [ -s "$pidfile" ] && kill "$(cat "$pidfile")" 2>/dev/null || true
  done
  if [ -n "$started_munge" ]; then pkill -x munged || true; fi
  if [ "$status" -ne 0 ]; then
    for log in "$work"/*.log "$work"/farm/logs/*; do
      [ -f "$log" ] && { echo "== $log"; tail -n 20 "$log"; }
    done
  fi
  sleep 0.5
  rm -rf "$work"
  exit "$status"
}
trap stop EXIT

# munge: its run directory owned by munge, the daemon run as munge (there is no systemd here).
if ! pgrep -x munged >/dev/null; then
  mkdir -p /run/munge && chown munge:munge /run/munge && chmod 755 /run/munge
  if [ ! -s /etc/munge/munge.key ]; then
    dd if=/dev/urandom of=/etc/munge/munge.key bs=1 count=1024 status=none
    chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
  fi
  runuser -u munge -- munged
  started_munge=1
fi

host=$(hostname -s)
memory=$(slurmd -C | sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p')
cpus=$(slurmd -C | sed -n 's/.*CPUs=\([0-9]*\).*/\1/p')
mkdir -p "$work/state" "$work/spool"
cat >"$SLURM_CONF" <<EOF
ClusterName=quatrace-test
SlurmctldHost=$host
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
SlurmUser=root
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/slurmctld.pid
SlurmdPidFile=$work/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MailProg=/bin/true
SchedulerParameters=batch_sched_delay=0
DependencyParameters=kill_invalid_depend
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MinJobAge=600
NodeName=$host CPUs=$cpus RealMemory=$memory State=UNKNOWN
PartitionName=quatrace Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
slurmctld
slurmd
for _ in $(seq 100); do
  state=$(sinfo -h -o %T 2>/dev/null || true)
  [ "$state" = idle ] && break
  sleep 0.2
done
[ "$state" = idle ] || { echo "slurm.sh: the node never became idle (state: $state)" >&2; exit 1; }
echo "slurm.sh: cluster up ($host, $cpus CPUs)"

scene=scenes/orbit.toml
# FARM_OPTIONS: other render options (to measure a heavier job).
read -r -a options <<<"${FARM_OPTIONS:---width 320 --height 192 --spp 4}"

# Submits the farm job and waits for it; prints its wall time.
farm() {
  local start end ids array merge
  start=$(date +%s.%N)
  ids=$("$quatrace" farm slurm "$scene" --frames 0..3 --tiles 4 -o "$work/farm/orbit.exr" \
    --submit --cpus-per-task 1 --max-running 8 -- "${options[@]}" | tee /dev/stderr |
    sed -n 's/^submitted: array job \([0-9]*\), merge job \([0-9]*\).*/\1 \2/p')
  read -r array merge <<<"$ids"
  [ -n "$merge" ] || { echo "slurm.sh: no job ids printed" >&2; exit 1; }
  for _ in $(seq 1500); do
    [ -z "$(squeue -h -j "$array,$merge" 2>/dev/null)" ] && break
    sleep 0.2
  done
  end=$(date +%s.%N)
  local final
  final=$(scontrol show job "$merge" | sed -n 's/.*JobState=\([A-Z_]*\).*/\1/p')
  [ "$final" = COMPLETED ] || { echo "slurm.sh: the merge job ended $final" >&2; exit 1; }
  if scontrol show job "$array" | grep -q 'JobState=\(FAILED\|CANCELLED\|TIMEOUT\)'; then
    echo "slurm.sh: a task of the array failed" >&2
    exit 1
  fi
  echo "slurm.sh: farm job (16 tasks + merge) took $(awk "BEGIN { print $end - $start }") s wall"
}

farm
start=$(date +%s.%N)
"$quatrace" render "$scene" --frames 0..3 -o "$work/whole/orbit.exr" -q "${options[@]}"
end=$(date +%s.%N)
echo "slurm.sh: one render --frames 0..3 process took $(awk "BEGIN { print $end - $start }") s wall"
for f in 0000 0001 0002 0003; do
  cmp "$work/farm/orbit_$f.exr" "$work/whole/orbit_$f.exr"
done
parts=$(ls "$work"/farm/parts/ | wc -l)
[ "$parts" -eq 16 ] || { echo "slurm.sh: $parts parts, not 16" >&2; exit 1; }
echo "slurm.sh: the 4 merged frames equal render --frames byte for byte"

# A resubmission (a retried or requeued array) finds every part and frame complete: nothing is
# rewritten.
before=$(stat -c '%n %Y %i' "$work"/farm/parts/* "$work"/farm/orbit_*.exr)
farm
after=$(stat -c '%n %Y %i' "$work"/farm/parts/* "$work"/farm/orbit_*.exr)
[ "$before" = "$after" ] || { echo "slurm.sh: the resubmission rewrote files" >&2; exit 1; }
echo "slurm.sh: a resubmission rewrote nothing"
