#!/bin/bash
# pwactl synth as a preemptible SLURM job that goes on until the result is written:
#
#   sbatch examples/slurm/synth.sbatch SPEC OUT [more pwactl synth options]
#
# Every start of the job runs the same command, `pwactl synth SPEC -o OUT --resume`: the
# first start begins the run in OUT.run/ (or $PWACTL_RUN_DIR), a start after a preemption
# or a time limit continues it, and a start after the result was written exits at once.
# 120 s before the time limit SLURM sends SIGTERM to this script (--signal=B:TERM@120),
# which passes it on to pwactl; pwactl writes a checkpoint and exits 75, and this script
# then puts the job back in the queue (scontrol requeue).  A preemption's SIGTERM
# (scancel --signal=TERM --full) is handled the same way.  See docs/batch.md.
#
# Environment: PWACTL (the command, default `pwactl` on PATH), PWACTL_RUN_DIR.
#SBATCH --job-name=pwactl-synth
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=2
#SBATCH --time=01:00:00
#SBATCH --signal=B:TERM@120
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=pwactl-synth-%j.log

set -u

if [[ $# -lt 2 ]]; then
    echo "usage: sbatch synth.sbatch SPEC OUT [pwactl synth options]" >&2
    exit 2
fi
spec=$1
out=$2
shift 2
run_dir=${PWACTL_RUN_DIR:-$out.run}
workers=${SLURM_CPUS_PER_TASK:-1}
start=$((${SLURM_RESTART_COUNT:-0} + 1))

log() { echo "[$(date -u +%Y-%m-%dT%H:%M:%SZ)] job ${SLURM_JOB_ID:-none} start $start: $*"; }

# With B: SLURM signals this shell only; bash runs a trap only once the foreground command
# ends, so pwactl runs in the background, and the trap passes the signal on.
child=
got_term=0
on_term() {
    got_term=1
    log "SIGTERM received: pwactl checkpoints and stops"
    if [[ -n $child ]]; then kill -TERM "$child" 2>/dev/null; fi
}
trap on_term TERM

log "on $(hostname -s), $workers workers: ${PWACTL:-pwactl} synth $spec -o $out --run-dir $run_dir --resume $*"
"${PWACTL:-pwactl}" synth "$spec" -o "$out" --run-dir "$run_dir" --resume --workers "$workers" "$@" &
child=$!
# `wait` returns early (status > 128) when the trap ran: wait again until pwactl has exited
while :; do
    wait "$child"
    rc=$?
    if ((rc > 128)) && kill -0 "$child" 2>/dev/null; then continue; fi
    break
done
if ((rc > 128)); then  # pwactl may have exited between the interrupted wait and the test
    wait "$child" 2>/dev/null
    status=$?
    ((status == 127)) || rc=$status
fi

case $rc in
    0)
        log "done: $out"
        exit 0 ;;
    75)
        reason="pwactl stopped with a checkpoint (exit 75)" ;;
    *)
        # a SIGTERM that came before pwactl had set up its handler kills it; the run
        # directory is still consistent (every file is written complete, then renamed)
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
