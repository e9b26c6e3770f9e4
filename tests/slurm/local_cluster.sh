#!/usr/bin/env bash
# A single-node SLURM cluster on this machine, for the batch tests and for trying
# examples/slurm/ by hand:
#
#   bash tests/slurm/local_cluster.sh up      # install (Debian packages) and start
#   bash tests/slurm/local_cluster.sh status  # exit 0 when the node takes jobs
#   bash tests/slurm/local_cluster.sh down    # stop the daemons, remove the config
#
# Needs root and apt-get (Debian/Ubuntu).  Runs munged, slurmctld and slurmd as daemons,
# no systemd: the partition `batch` holds this machine's node with the CPUs and memory
# that `slurmd -C` reports.  State and logs live under $PWACTL_SLURM_DIR (default
# /var/tmp/pwactl-slurm); /etc/slurm/slurm.conf is written by `up` and removed by `down`
# (a slurm.conf that this script did not write is never touched: `up` then refuses).
set -euo pipefail

STATE=${PWACTL_SLURM_DIR:-/var/tmp/pwactl-slurm}
CONF=/etc/slurm/slurm.conf
MARK="# written by pwactl tests/slurm/local_cluster.sh"
PACKAGES=(munge slurmctld slurmd slurm-client)

say() { echo "local_cluster: $*" >&2; }
die() { say "FAILED: $*"; exit 1; }

ours() { [[ -f $CONF ]] && head -n 1 "$CONF" | grep -qxF "$MARK"; }

node_state() { sinfo -h -N -o %T 2>/dev/null | head -n 1; }

ready() {
    command -v sinfo >/dev/null && ours && scontrol ping >/dev/null 2>&1 \
        && [[ $(node_state) == idle || $(node_state) == mixed || $(node_state) == allocated ]]
}

install_packages() {
    local missing=()
    for p in "${PACKAGES[@]}"; do
        dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
    done
    ((${#missing[@]})) || return 0
    command -v apt-get >/dev/null || die "apt-get not found: install ${missing[*]} by hand"
    [[ $(id -u) == 0 ]] || die "must run as root to install ${missing[*]}"
    say "installing ${missing[*]}"
    apt-get update -q >"$STATE/apt.log" 2>&1 || { tail -n 20 "$STATE/apt.log" >&2; die "apt-get update"; }
    # no daemon starts at install time (there is no init system to start it here anyway)
    DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
        "${missing[@]}" >>"$STATE/apt.log" 2>&1 \
        || { tail -n 20 "$STATE/apt.log" >&2; die "apt-get install ${missing[*]}"; }
}

write_conf() {
    local host node
    host=$(hostname -s)
    # e.g. "NodeName=vm CPUs=2 Boards=1 SocketsPerBoard=1 CoresPerSocket=2 ThreadsPerCore=1
    # RealMemory=24105": what slurmd will report, so the node registers without a mismatch
    node=$(slurmd -C | head -n 1)
    [[ $node == NodeName=* ]] || die "slurmd -C printed: $node"
    if [[ -f $CONF ]] && ! ours; then
        die "$CONF exists and was not written by this script; not touching it"
    fi
    mkdir -p /etc/slurm
    cat >"$CONF" <<EOF
$MARK
ClusterName=pwactl-local
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
# a requeued job waits cred_expire seconds before it may start again (default 120)
AuthInfo=cred_expire=10
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/d
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
# no cgroups in a container: processes tracked through /proc, no binding
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
# a requeued job is started again at the next scheduling pass, which these make frequent
SchedulerParameters=sched_interval=5,bf_interval=5,sched_min_interval=100000
JobRequeue=1
ReturnToService=2
# seconds from a time limit's SIGTERM to the SIGKILL
KillWait=30
# finished jobs stay visible to scontrol for an hour
MinJobAge=3600
$node State=UNKNOWN
PartitionName=batch Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
    if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
        return 0
    fi
    [[ -f /etc/munge/munge.key ]] || { mungekey --create >/dev/null 2>&1 || die "mungekey --create"; }
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
    install -d -o munge -g munge -m 0755 /run/munge
    install -d -o munge -g munge -m 0700 /var/log/munge /var/lib/munge
    runuser -u munge -- /usr/sbin/munged || die "munged did not start (see /var/log/munge/munged.log)"
    touch "$STATE/munged.ours"
    for _ in $(seq 50); do
        munge -n 2>/dev/null | unmunge >/dev/null 2>&1 && return 0
        sleep 0.1
    done
    die "munge credentials do not round-trip (munge -n | unmunge)"
}

stop_pidfile() {
    local f=$1 pid
    [[ -f $f ]] || return 0
    pid=$(cat "$f")
    if [[ -n $pid ]] && kill -0 "$pid" 2>/dev/null; then
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$f"
}

up() {
    mkdir -p "$STATE"
    if ready; then
        say "already up: $(sinfo -h -o '%P %D node(s) %c CPUs %T')"
        return 0
    fi
    install_packages
    write_conf
    mkdir -p "$STATE/ctld" "$STATE/d"
    start_munge
    stop_pidfile "$STATE/slurmd.pid"
    stop_pidfile "$STATE/slurmctld.pid"
    # -c: a clean start (no jobs from an earlier cluster); -i: ignore stale state files
    slurmctld -c -i || { tail -n 20 "$STATE/slurmctld.log" >&2; die "slurmctld did not start"; }
    slurmd || { tail -n 20 "$STATE/slurmd.log" >&2; die "slurmd did not start"; }
    for _ in $(seq 120); do
        if ready; then
            say "up: $(sinfo -h -o '%P %D node(s) %c CPUs %T') (logs in $STATE)"
            return 0
        fi
        sleep 0.5
    done
    say "slurmctld.log:"; tail -n 20 "$STATE/slurmctld.log" >&2 || true
    say "slurmd.log:"; tail -n 20 "$STATE/slurmd.log" >&2 || true
    die "the node did not become idle within 60 s (state: $(node_state || true))"
}

down() {
    if command -v squeue >/dev/null && ours && scontrol ping >/dev/null 2>&1; then
        squeue -h -o %i | xargs -r scancel 2>/dev/null || true
    fi
    stop_pidfile "$STATE/slurmd.pid"
    stop_pidfile "$STATE/slurmctld.pid"
    if ours; then rm -f "$CONF"; fi
    if [[ -f $STATE/munged.ours ]]; then  # only a munged that `up` started
        stop_pidfile /run/munge/munged.pid
        rm -f "$STATE/munged.ours"
    fi
    say "down"
}

case ${1:-} in
    up) up ;;
    down) down ;;
    status) ready ;;
    *) echo "usage: $0 up|down|status" >&2; exit 2 ;;
esac
