#!/usr/bin/env bash
# Single-node Slurm test cluster (munged + slurmctld + slurmd) living entirely under DIR.
#
#   tests/slurm/cluster.sh start DIR   # prints `export ...` lines on stdout; eval them
#   tests/slurm/cluster.sh stop  DIR   # idempotent; safe after a failed start
#   tests/slurm/cluster.sh status DIR  # exit 0 iff all three daemons are alive
#
#   eval "$(tests/slurm/cluster.sh start /tmp/slurm-test)"
#
# Needs the Debian 12 packages slurmctld slurmd slurm-client munge (Slurm 22.05) and root
# (SlurmUser=root; slurmd must run as root to start jobs).  Cgroup-free configuration, so it
# works in containers (gVisor included).  Everything (config, munge key and socket, state,
# spool, logs, pid files) is under DIR; start wipes DIR's old state, so job ids restart at 1.
#
# Environment (all optional):
#   SLURM_TEST_CTLD_PORT     slurmctld port            (default 16817)
#   SLURM_TEST_SLURMD_PORT   slurmd port               (default 16818)
#   SLURM_TEST_TIMEOUT       seconds per bounded wait  (default 30)
#   SLURM_TEST_CRED_EXPIRE   AuthInfo cred_expire: also the delay between a requeued job's
#                            end and its next start (Slurm default 120; minimum 5; default 5)
#   SLURM_TEST_MIN_JOB_AGE   MinJobAge, seconds a finished job stays visible in squeue /
#                            scontrol show job (default 60)
# Progress and errors go to stderr; on failure exactly one line starting with
# "cluster.sh: ERROR:" names what is missing or broke, and whatever was started is stopped.
set -u -o pipefail

PROG=cluster.sh
MARK_VAR=SUCCESSRL_SLURM_TEST_DIR   # put in the daemons' environment, to find strays on stop

log() { echo "$PROG: $*" >&2; }
die() { echo "$PROG: ERROR: $*" >&2; exit 1; }

usage() { echo "usage: $PROG start|stop|status DIR" >&2; exit 2; }

[ $# -eq 2 ] || usage
[[ "${SLURM_TEST_TIMEOUT:-30}" =~ ^[1-9][0-9]*$ ]] || die "SLURM_TEST_TIMEOUT must be a positive integer"
CMD=$1
DIR=$(realpath -m -- "$2") || die "bad DIR '$2'"
case "$DIR" in /|"") die "refusing DIR '$DIR'";; esac

CTLD_PORT=${SLURM_TEST_CTLD_PORT:-16817}
SLURMD_PORT=${SLURM_TEST_SLURMD_PORT:-16818}
TIMEOUT=${SLURM_TEST_TIMEOUT:-30}
CRED_EXPIRE=${SLURM_TEST_CRED_EXPIRE:-5}
MIN_JOB_AGE=${SLURM_TEST_MIN_JOB_AGE:-60}

CONF=$DIR/slurm.conf
RUN=$DIR/run
LOGD=$DIR/log
MUNGE_DIR=$DIR/munge
MUNGE_SOCK=$MUNGE_DIR/munge.socket.2
NAMES="slurmd slurmctld munged"          # stop order

pid_of() {   # pid_of NAME -> pid from DIR/run/NAME.pid if that process is alive
    local f=$RUN/$1.pid p
    [ -r "$f" ] || return 1
    p=$(tr -dc 0-9 <"$f")
    [ -n "$p" ] && alive "$p" && echo "$p"
}

# Harmless errors every 22.05 daemon logs at start (no PMIx library; fresh state dir).
NOISE='pmix|PMIx|MPI: Cannot create context|state file|Trying backup state'
last_err() {   # last_err LOGFILE... -> the most telling line of a daemon's logs
    local l
    l=$(cat "$@" 2>/dev/null | grep -iE 'fatal' | tail -n 1)
    [ -n "$l" ] || l=$(cat "$@" 2>/dev/null | grep -iE 'error' | grep -vE "$NOISE" | tail -n 1)
    [ -n "$l" ] || l=$(cat "$@" 2>/dev/null | grep -v '^$' | tail -n 1)
    [ -n "$l" ] || l="(no log output in $*)"
    echo "$l"
}

# Processes whose environment carries our marker (slurmstepd and daemons), plus their
# descendants (batch shells and job processes).
marked_pids() {
    local e p want="$MARK_VAR=$DIR" roots=() all kids
    for e in /proc/[0-9]*/environ; do
        p=${e#/proc/}; p=${p%/environ}
        [ "$p" = $$ ] && continue
        if { tr '\0' '\n' <"$e"; } 2>/dev/null | grep -qxF -- "$want"; then roots+=("$p"); fi
    done
    [ ${#roots[@]} -gt 0 ] || return 0
    all=" ${roots[*]} "
    kids=("${roots[@]}")
    while [ ${#kids[@]} -gt 0 ]; do
        local next=() k c
        for k in "${kids[@]}"; do
            for c in $(cat /proc/"$k"/task/*/children 2>/dev/null); do
                case "$all" in *" $c "*) ;; *) all="$all$c "; next+=("$c");; esac
            done
        done
        kids=("${next[@]+"${next[@]}"}")
    done
    echo $all
}

alive() {   # alive PID -> 0 if the process exists and is not a zombie
    kill -0 "$1" 2>/dev/null || return 1
    local st; st=$(awk '{print $3}' "/proc/$1/stat" 2>/dev/null)
    [ "$st" != Z ]
}

wait_gone() {   # wait_gone SECONDS PID... -> 0 when none alive, else prints the survivors
    local end=$((SECONDS + $1)) p left; shift
    while :; do
        left=
        for p in "$@"; do alive "$p" && left="$left $p"; done
        [ -z "$left" ] && return 0
        [ $SECONDS -ge $end ] && { echo "$left"; return 1; }
        sleep 0.1
    done
}

do_stop() {
    local n p pids=() left
    if [ -f "$CONF" ] && pid_of slurmctld >/dev/null && pid_of munged >/dev/null; then
        # cancel jobs first so slurmstepd can clean up its children itself
        local jobs
        jobs=$(SLURM_CONF=$CONF timeout 5 squeue -h -o %A 2>/dev/null | sort -u | tr '\n' ' ')
        if [ -n "${jobs// /}" ]; then
            SLURM_CONF=$CONF timeout 5 scancel $jobs 2>/dev/null
            local end=$((SECONDS + TIMEOUT))
            while [ $SECONDS -lt $end ] && [ -n "$(SLURM_CONF=$CONF timeout 5 squeue -h -t R,CG,S -o %A 2>/dev/null)" ]; do
                sleep 0.5
            done
        fi
    fi
    # all three at once: each takes ~2 s to exit after SIGTERM
    local daemons=()
    for n in $NAMES; do p=$(pid_of "$n") && daemons+=("$p"); done
    if [ ${#daemons[@]} -gt 0 ]; then
        kill -TERM "${daemons[@]}" 2>/dev/null
        if ! left=$(wait_gone "$TIMEOUT" "${daemons[@]}"); then
            log "pids$left ignored SIGTERM for ${TIMEOUT}s; sending SIGKILL"
            kill -KILL $left 2>/dev/null
            left=$(wait_gone 5 $left) || { log "ERROR: daemons survive SIGKILL:$left"; return 1; }
        fi
    fi
    for n in $NAMES; do rm -f "$RUN/$n.pid"; done
    # strays: slurmstepd and job processes left behind, daemons whose pid file was lost
    read -r -a pids <<<"$(marked_pids)"
    if [ ${#pids[@]} -gt 0 ]; then
        kill -TERM "${pids[@]}" 2>/dev/null
        if ! left=$(wait_gone 5 "${pids[@]}"); then
            kill -KILL $left 2>/dev/null
            left=$(wait_gone 5 $left) || { log "ERROR: processes survive SIGKILL:$left"; return 1; }
        fi
    fi
    rm -f "$MUNGE_SOCK" "$MUNGE_SOCK.lock"
    return 0
}

fail() {   # fail MESSAGE: stop what we started, print the one error line, exit 1
    do_stop >/dev/null 2>&1
    die "$*"
}

write_conf() {
    local host=$1 cpus=$2 mem=$3 topo=$4
    cat >"$CONF" <<EOF
# generated by tests/slurm/cluster.sh -- single-node test cluster under $DIR
ClusterName=successrl-test
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCK,cred_expire=$CRED_EXPIRE
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool/slurmd
SlurmctldPidFile=$RUN/slurmctld.pid
SlurmdPidFile=$RUN/slurmd.pid
SlurmctldLogFile=$LOGD/slurmctld.log
SlurmdLogFile=$LOGD/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
PlugStackConfig=$DIR/plugstack.conf
MailProg=/bin/true
# no cgroups (containers)
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
# finished-job record without slurmdbd; read by: sacct -c
JobCompType=jobcomp/filetxt
JobCompLoc=$LOGD/jobcomp.log
MpiDefault=none
SwitchType=switch/none
LaunchType=launch/slurm
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
# main loop every 1 s (default 60): a requeued job leaves BeginTime within ~1 s of EligibleTime
SchedulerParameters=sched_interval=1,sched_min_interval=0,bf_interval=1
# fast turnaround for tests
ReturnToService=2
# reject at submit time (sbatch exits 1) instead of pending with Reason=PartitionTimeLimit
EnforcePartLimits=ALL
JobRequeue=1
KillWait=3
MinJobAge=$MIN_JOB_AGE
InactiveLimit=0
OverTimeLimit=0
MessageTimeout=10
SlurmdTimeout=60
SlurmctldTimeout=60
BatchStartTimeout=10
TreeWidth=16
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus $topo RealMemory=$mem State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
PartitionName=short Nodes=$host Default=NO MaxTime=00:10:00 State=UP
EOF
    : >"$DIR/plugstack.conf"
}

port_busy() {   # port_busy PORT -> 0 if something listens on it
    if command -v ss >/dev/null 2>&1; then
        ss -Htln "sport = :$1" 2>/dev/null | grep -q .
    else
        (exec 3<>/dev/tcp/127.0.0.1/"$1") 2>/dev/null
    fi
}

spawn() {   # spawn NAME LOGFILE CMD... -> starts CMD (foreground mode) in its own session
    local name=$1 lf=$2; shift 2
    env "$MARK_VAR=$DIR" setsid "$@" </dev/null >>"$lf" 2>&1 &
    echo $! >"$RUN/$name.pid"
}

# bounded wait: wait_for WHAT DAEMON TEST-CMD...; fails if DAEMON dies or time runs out
wait_for() {
    local what=$1 d=$2 end=$((SECONDS + TIMEOUT)) lf
    lf="$LOGD/$d.log $LOGD/$d.out"; shift 2
    while :; do
        "$@" >/dev/null 2>&1 && return 0
        pid_of "$d" >/dev/null || fail "$d exited while waiting for $what: $(last_err $lf)"
        if [ $SECONDS -ge $end ]; then
            local seen=
            [ "$d" = slurmd ] && seen="; sinfo says: $(timeout 5 sinfo -h -N -o '%N %T %E' 2>&1 | head -n 1)"
            fail "timed out after ${TIMEOUT}s waiting for $what$seen; $d log: $(last_err $lf)"
        fi
        sleep 0.2
    done
}

do_start() {
    local b missing=
    for b in munged mungekey munge unmunge slurmctld slurmd sinfo scontrol sbatch squeue scancel; do
        command -v "$b" >/dev/null 2>&1 || missing="$missing $b"
    done
    [ -z "$missing" ] || die "not installed:$missing: apt-get install slurmctld slurmd slurm-client munge"
    [ "$(id -u)" -eq 0 ] || die "must run as root (slurmd runs jobs as their submitting user)"

    local p
    for p in "$CTLD_PORT" "$SLURMD_PORT" "$CRED_EXPIRE" "$MIN_JOB_AGE"; do
        [[ "$p" =~ ^[0-9]+$ ]] || die "not a number: '$p' (SLURM_TEST_* settings)"
    done
    # slurmctld logs "AuthInfo=cred_expire=N invalid" for N < 5 and silently uses 120
    [ "$CRED_EXPIRE" -ge 5 ] || die "SLURM_TEST_CRED_EXPIRE must be >= 5 (got $CRED_EXPIRE)"
    [ "$CTLD_PORT" -ge 1 ] && [ "$CTLD_PORT" -le 65535 ] && [ "$SLURMD_PORT" -ge 1 ] \
        && [ "$SLURMD_PORT" -le 65535 ] && [ "$CTLD_PORT" -ne "$SLURMD_PORT" ] \
        || die "bad ports $CTLD_PORT/$SLURMD_PORT (SLURM_TEST_CTLD_PORT / SLURM_TEST_SLURMD_PORT)"
    mkdir -p "$DIR" || die "cannot create $DIR"
    do_stop >/dev/null 2>&1   # a cluster already running under the same DIR is restarted

    for p in "$CTLD_PORT" "$SLURMD_PORT"; do
        port_busy "$p" && die "port $p already in use (set SLURM_TEST_CTLD_PORT / SLURM_TEST_SLURMD_PORT)"
    done

    rm -rf "$DIR/state" "$DIR/spool" "$RUN" "$LOGD" "$MUNGE_DIR"
    mkdir -p "$DIR/state" "$DIR/spool/slurmd" "$RUN" "$LOGD" "$MUNGE_DIR" || die "cannot populate $DIR"
    chmod 0755 "$MUNGE_DIR"   # munged wants a+x on the socket dir; the key itself is 0600
    chmod 0700 "$DIR/state"

    # munge ----------------------------------------------------------------------------------
    local mk_out
    mk_out=$(mungekey --create --keyfile="$MUNGE_DIR/munge.key" --force 2>&1) \
        || die "mungekey failed: $mk_out"
    chmod 0600 "$MUNGE_DIR/munge.key"
    # --foreground: munged logs to stderr, i.e. to log/munged.log
    spawn munged "$LOGD/munged.log" munged --foreground --force \
        --socket="$MUNGE_SOCK" --key-file="$MUNGE_DIR/munge.key" --pid-file="$RUN/munged.pid" \
        --seed-file="$MUNGE_DIR/munged.seed"
    wait_for "munged socket $MUNGE_SOCK" munged test -S "$MUNGE_SOCK"
    wait_for "munge round trip" munged \
        sh -c "munge -n --socket='$MUNGE_SOCK' | unmunge --socket='$MUNGE_SOCK'"

    # slurm.conf -----------------------------------------------------------------------------
    local host cpus memkb mem topo hw
    host=$(hostname -s) || die "hostname -s failed"
    hw=$(timeout 10 slurmd -C 2>/dev/null | head -n 1)
    cpus=$(nproc)
    topo=
    if [ -n "$hw" ]; then
        local c; c=$(sed -n 's/.* CPUs=\([0-9]*\).*/\1/p' <<<"$hw")
        [ -n "$c" ] && cpus=$c
        topo=$(grep -oE '(Boards|SocketsPerBoard|CoresPerSocket|ThreadsPerCore)=[0-9]+' <<<"$hw" | tr '\n' ' ')
    fi
    memkb=$(awk '/^MemTotal:/ {print $2}' /proc/meminfo)
    mem=$(( memkb / 1024 * 90 / 100 ))
    [ "$mem" -gt 0 ] || mem=1
    write_conf "$host" "$cpus" "$mem" "$topo"
    export SLURM_CONF=$CONF

    # slurmctld, slurmd ------------------------------------------------------------------------
    spawn slurmctld "$LOGD/slurmctld.out" slurmctld -D -f "$CONF"
    wait_for "slurmctld to answer (scontrol ping)" slurmctld \
        sh -c 'timeout 5 scontrol ping | grep -q "is UP"'
    spawn slurmd "$LOGD/slurmd.out" slurmd -D -f "$CONF" -N "$host"
    wait_for "node $host to be idle in sinfo" slurmd \
        sh -c "timeout 5 sinfo -h -n '$host' -o %T | grep -qx idle"
    pid_of slurmctld >/dev/null || fail "slurmctld exited: $(last_err "$LOGD/slurmctld.log" "$LOGD/slurmctld.out")"

    echo "export SLURM_CONF=$CONF"
}

case "$CMD" in
    start)
        t0=$(date +%s.%N)
        do_start
        log "cluster up in $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN{printf "%.1f", b-a}')s (DIR=$DIR)"
        ;;
    stop)
        do_stop || exit 1
        ;;
    status)
        ok=0
        for n in $NAMES; do
            if p=$(pid_of "$n"); then log "$n running (pid $p)"; else log "$n not running"; ok=1; fi
        done
        exit $ok
        ;;
    *) usage ;;
esac
