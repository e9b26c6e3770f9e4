#!/bin/bash
# pwactl synth on several nodes: a dask.distributed cluster started inside the allocation.
#
#   sbatch examples/slurm/synth-dask.sbatch SPEC OUT [more pwactl synth options]
#
# The batch shell (on the first node) runs the dask scheduler and pwactl; `srun` starts one
# `dask worker` per task, with one single-threaded worker process per CPU of the task (the
# synthesis' tasks are Python: threads of one process would share one interpreter lock).
# The scheduler, the workers and pwactl find each other through the scheduler file, which
# must be on storage every node sees (here: beside the run directory).  Preemption and the
# time limit are handled as in synth.sbatch: SIGTERM reaches pwactl, which checkpoints and
# exits 75, and the job requeues itself.  See docs/batch.md.
#
# Environment: PWACTL (default `pwactl`), DASK (default `dask`), PWACTL_RUN_DIR,
# DASK_INTERFACE (the network interface the scheduler and workers use, e.g. ib0).
#SBATCH --job-name=pwactl-dask
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --time=04:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=pwactl-dask-%j.log

set -u

if [[ $# -lt 2 ]]; then
    echo "usage: sbatch synth-dask.sbatch SPEC OUT [pwactl synth options]" >&2
    exit 2
fi
spec=$1
out=$2
shift 2
run_dir=${PWACTL_RUN_DIR:-$out.run}
start=$((${SLURM_RESTART_COUNT:-0} + 1))
scheduler_file=$(dirname "$run_dir")/dask-scheduler-${SLURM_JOB_ID:-local}.json
rm -f "$scheduler_file"  # a file left by an earlier start names a scheduler that is gone

log() { echo "[$(date -u +%Y-%m-%dT%H:%M:%SZ)] job ${SLURM_JOB_ID:-none} start $start: $*"; }

child=
got_term=0
on_term() {
    got_term=1
    log "SIGTERM received: pwactl checkpoints and stops"
    if [[ -n $child ]]; then kill -TERM "$child" 2>/dev/null; fi
}
trap on_term TERM

stop_cluster() {
    kill -TERM "$workers_pid" "$scheduler_pid" 2>/dev/null
    wait "$workers_pid" "$scheduler_pid" 2>/dev/null
    rm -f "$scheduler_file"
}

interface=()
if [[ -n ${DASK_INTERFACE:-} ]]; then interface=(--interface "$DASK_INTERFACE"); fi
# --port 0: a free port (another job's scheduler may run on the same node)
"${DASK:-dask}" scheduler --scheduler-file "$scheduler_file" --port 0 --no-dashboard \
    "${interface[@]}" &
scheduler_pid=$!
srun --ntasks="${SLURM_NTASKS:-1}" "${DASK:-dask}" worker --scheduler-file "$scheduler_file" \
    --nworkers "${SLURM_CPUS_PER_TASK:-1}" --nthreads 1 --no-dashboard \
    --local-directory "${TMPDIR:-/tmp}" "${interface[@]}" &
workers_pid=$!

log "on $(hostname -s), ${SLURM_NTASKS:-1} dask worker tasks: ${PWACTL:-pwactl} synth $spec -o $out --run-dir $run_dir --resume --scheduler-file $scheduler_file $*"
# pwactl waits for the scheduler file and a first worker (120 s at most)
"${PWACTL:-pwactl}" synth "$spec" -o "$out" --run-dir "$run_dir" --resume \
    --scheduler-file "$scheduler_file" "$@" &
child=$!
while :; do
    wait "$child"
    rc=$?
    if ((rc > 128)) && kill -0 "$child" 2>/dev/null; then continue; fi
    break
done
if ((rc > 128)); then
    wait "$child" 2>/dev/null
    status=$?
    ((status == 127)) || rc=$status
fi
stop_cluster

case $rc in
    0)
        log "done: $out"
        exit 0 ;;
    75)
        reason="pwactl stopped with a checkpoint (exit 75)" ;;
    *)
        if ((got_term && rc > 128)); then
            reason="pwactl ended by the signal (exit $rc)"
        else
            log "pwactl failed (exit $rc); not requeued"
            exit "$rc"
        fi ;;
esac
if [[ -z ${SLURM_JOB_ID:-} ]]; then
    log "$reason; not under SLURM: run the same command again to continue"
    exit 75
fi
job_state() {
    scontrol show job "$SLURM_JOB_ID" 2>/dev/null | grep -o 'JobState=[A-Z_]*' | head -n 1 | cut -d= -f2
}
# The requeue ends this very job: SLURM signals it while scontrol still runs, which killed
# scontrol and logged a second SIGTERM.  Ignored from here (scontrol inherits that).
trap '' TERM
case $(job_state) in
    CANCELLED*)  # scancel JOBID: the user stops the job; SLURM's signal reached pwactl
        log "$reason; job $SLURM_JOB_ID was cancelled: not requeued (sbatch the same" \
            "command, or pwactl resume $run_dir, continues the run)"
        exit 75 ;;
    PENDING|REQUEUE*)  # scontrol requeue by an admin, or a preemption in REQUEUE mode
        log "$reason; SLURM has already requeued job $SLURM_JOB_ID"
        exit 0 ;;
esac
log "$reason; requeueing job $SLURM_JOB_ID"
if scontrol requeue "$SLURM_JOB_ID"; then
    exit 0  # the job is pending again; SLURM starts it anew (this script from the top)
fi
case $(job_state) in
    PENDING|REQUEUE*)
        log "SLURM has already requeued job $SLURM_JOB_ID"
        exit 0 ;;
esac
log "scontrol requeue failed: submit the job again (it continues the run)"
exit 75
