#!/usr/bin/env bash
# End-to-end test of profiles/slurm on a throwaway one-node Slurm cluster (`make test-slurm`).
#
#   bash tests/slurm/run.sh [WORKFLOW_DIR]   # default: the repository root
#   bash tests/slurm/run.sh --selftest       # tiny stand-in workflow (tests/slurm/selftest)
#
# Steps: install slurm-wlm + munge with apt-get when missing; write a one-node slurm.conf to
# /etc/slurm (the plugin's in-job srun drops SLURM_CONF, so it must live there); start munged
# (unless one already answers), slurmctld and slurmd as background processes of this script;
# run the workflow on config/test.yaml through profiles/slurm (memory requests capped to the
# node, see make_test_profile.py) in a temp copy; run it again locally in another temp copy;
# compare the deterministic outputs (compare_outputs.py); stop exactly the daemons it started.
#
# It never touches a Slurm it did not start: when slurmctld/slurmd already run, or
# /etc/slurm/slurm.conf exists without this script's marker line, it refuses (exit 2), or with
# KAGUYADEM_SLURM_SKIP_IF_PRESENT=1 prints SKIP and exits 0. Needs root (apt-get, daemons).
#
# Environment:
#   KAGUYADEM_SLURM_SKIP_IF_PRESENT=1  skip (exit 0) instead of refusing when a Slurm is present
#   KAGUYADEM_SLURM_CONFIGFILE         workflow config, relative to WORKFLOW_DIR (config/test.yaml)
#   KAGUYADEM_SLURM_OVERLAY            config file(s) given after it in both runs, to make them
#                                      comparable (tests/slurm/deterministic.yaml; "" for none)
#   KAGUYADEM_SLURM_PROFILE            profile to test (REPO/profiles/slurm)
#   KAGUYADEM_SLURM_COPY               what to copy from WORKFLOW_DIR into each run directory
#                                      ("Snakefile workflow config envs kaguyadem profiles")
#   KAGUYADEM_SLURM_EXCLUDE            extra globs (relative to results/) not to compare
#   KAGUYADEM_SLURM_IGNORE_KEYS        extra JSON keys / CSV columns not to compare
#   KAGUYADEM_SLURM_TIMEOUT            seconds allowed for each workflow run (1800)
#   KAGUYADEM_SLURM_KEEP=1             keep the temp dir (logs, both runs) even on success
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
HERE="$REPO/tests/slurm"
PYTHON=${PYTHON:-$REPO/.venv/bin/python}
SNAKEMAKE=${SNAKEMAKE:-$REPO/.venv/bin/snakemake}
MARKER="kaguyadem-test-slurm: written by tests/slurm/run.sh, removed when it ends"
CONF=/etc/slurm/slurm.conf
GRES_CONF=/etc/slurm/gres.conf
MUNGE_KEY=/etc/munge/munge.key
PARTITION=kaguyadem
CTLD_PORT=6817
SLURMD_PORT=6818
RUN_TIMEOUT=${KAGUYADEM_SLURM_TIMEOUT:-1800}

step() { printf '[test-slurm %4ds] %s\n' "$SECONDS" "$*"; }
fail() {
    step "FAIL: $*"
    exit 1
}

# ---------------------------------------------------------------- arguments
SELFTEST=0
WORKFLOW_DIR=$REPO
case "${1:-}" in
    -h | --help)
        sed -n '2,27p' "${BASH_SOURCE[0]}"
        exit 0
        ;;
    --selftest) SELFTEST=1 ;;
    "") ;;
    *) WORKFLOW_DIR=$(cd "$1" && pwd) ;;
esac
if [ "$SELFTEST" = 1 ]; then
    WORKFLOW_DIR=$HERE/selftest
    CONFIGFILE=""
    COPY_ITEMS="Snakefile"
else
    CONFIGFILE=${KAGUYADEM_SLURM_CONFIGFILE:-config/test.yaml}
    COPY_ITEMS=${KAGUYADEM_SLURM_COPY:-Snakefile workflow config envs kaguyadem profiles}
    [ -f "$WORKFLOW_DIR/Snakefile" ] || fail "no Snakefile in $WORKFLOW_DIR"
    [ -f "$WORKFLOW_DIR/$CONFIGFILE" ] || fail "no $CONFIGFILE in $WORKFLOW_DIR"
fi
PROFILE=${KAGUYADEM_SLURM_PROFILE:-$REPO/profiles/slurm}
[ -f "$PROFILE/config.yaml" ] || fail "no $PROFILE/config.yaml"
[ -x "$SNAKEMAKE" ] || fail "no snakemake at $SNAKEMAKE (make the .venv first)"
# ---------------------------------------------------------------- is a foreign Slurm here?
foreign_slurm() {
    if pgrep -x slurmctld >/dev/null || pgrep -x slurmd >/dev/null; then
        echo "a slurmctld or slurmd is already running"
    elif [ -e "$CONF" ] && ! grep -qF "$MARKER" "$CONF"; then
        echo "$CONF exists and was not written by this script"
    elif [ -e "$GRES_CONF" ] && ! grep -qF "$MARKER" "$GRES_CONF"; then
        echo "$GRES_CONF exists and was not written by this script"
    fi
}
refuse_if_foreign() {
    local why
    why=$(foreign_slurm)
    [ -z "$why" ] && return 0
    if [ "${KAGUYADEM_SLURM_SKIP_IF_PRESENT:-0}" = 1 ]; then
        step "SKIP: $why; this test only runs on a machine without a Slurm of its own"
        exit 0
    fi
    step "REFUSED: $why; this test never touches a Slurm it did not start"
    step "(set KAGUYADEM_SLURM_SKIP_IF_PRESENT=1 to skip instead of failing)"
    exit 2
}
refuse_if_foreign
[ "$(id -u)" = 0 ] || fail "needs root (apt-get, /etc/slurm, slurmd); run it as root"

# ---------------------------------------------------------------- install
missing=""
for tool in munged munge unmunge slurmctld slurmd sinfo squeue sbatch srun scancel; do
    command -v "$tool" >/dev/null || missing="$missing $tool"
done
TMP=$(mktemp -d /tmp/kaguyadem-slurm.XXXXXX)
chmod 755 "$TMP"
mkdir -p "$TMP/state/log" "$TMP/state/ctld" "$TMP/state/slurmd" "$TMP/munge"
LOG=$TMP/state/log
if [ -n "$missing" ]; then
    step "install: slurmctld slurmd slurm-client munge with apt-get (missing:$missing)"
    if ! {
        apt-get update -qq &&
            DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
                slurmctld slurmd slurm-client munge
    } >"$LOG/apt.log" 2>&1; then
        tail -n 20 "$LOG/apt.log"
        fail "apt-get install failed (log above)"
    fi
    refuse_if_foreign # a distribution may start its own daemons on install
else
    step "install: slurm-wlm and munge already present"
fi
# The executor plugin (pyproject's `slurm` extra; the same pin as there).
PLUGIN="snakemake-executor-plugin-slurm==2.8.0"
if ! "$PYTHON" -c "import snakemake_executor_plugin_slurm" 2>/dev/null; then
    step "install: $PLUGIN into $(dirname "$(dirname "$PYTHON")")"
    "$PYTHON" -m pip install -q "$PLUGIN" || fail "pip install $PLUGIN failed"
fi

# ---------------------------------------------------------------- cleanup (runs on any exit)
MUNGED_PID=""
CHILD_PID=""
CTLD_PID=""
SLURMD_PID=""
CREATED_KEY=0
CREATED_MUNGE_RUN=0
WROTE_CONF=0

stop_pid() { # stop_pid NAME PID: TERM, wait up to 15 s, then KILL (only this PID)
    local name=$1 pid=$2 i
    [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null || return 0
    kill -TERM "$pid" 2>/dev/null || true
    for i in $(seq 30); do
        kill -0 "$pid" 2>/dev/null || break
        sleep 0.5
    done
    if kill -0 "$pid" 2>/dev/null; then
        kill -KILL "$pid" 2>/dev/null || true
        step "stop: $name (pid $pid) killed after 15 s"
    fi
    wait "$pid" 2>/dev/null || true
}

cleanup() {
    local rc=$?
    trap - EXIT INT TERM
    set +e
    if [ -n "$CHILD_PID" ]; then # a workflow run was interrupted: let snakemake cancel its jobs
        stop_pid snakemake "$CHILD_PID"
    fi
    if [ -n "$CTLD_PID" ] && kill -0 "$CTLD_PID" 2>/dev/null; then
        scancel --partition="$PARTITION" 2>/dev/null
        for _ in $(seq 20); do
            [ -z "$(squeue -h -p "$PARTITION" -t PD,R,CG 2>/dev/null)" ] && break
            sleep 0.5
        done
    fi
    stop_pid slurmd "$SLURMD_PID"
    stop_pid slurmctld "$CTLD_PID"
    stop_pid munged "$MUNGED_PID"
    [ -n "$CTLD_PID$SLURMD_PID$MUNGED_PID" ] && step "stop: daemons started by this script stopped"
    if [ "$WROTE_CONF" = 1 ]; then
        for f in "$CONF" "$GRES_CONF"; do
            [ -f "$f" ] && grep -qF "$MARKER" "$f" && rm -f "$f"
        done
    fi
    [ "$CREATED_KEY" = 1 ] && rm -f "$MUNGE_KEY"
    [ "$CREATED_MUNGE_RUN" = 1 ] && rm -rf /run/munge
    if [ "$rc" = 0 ] && [ "${KAGUYADEM_SLURM_KEEP:-0}" != 1 ]; then
        rm -rf "$TMP"
    else
        step "kept logs and run directories in $TMP"
    fi
    if [ "$rc" = 0 ]; then
        step "PASS (${SECONDS}s)"
        echo "test-slurm: 1 passed, 0 failed"
    else
        step "FAILED with exit code $rc (${SECONDS}s)"
        echo "test-slurm: 0 passed, 1 failed"
    fi
    exit "$rc"
}
trap cleanup EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

show_logs() {
    local f
    for f in "$@"; do
        [ -s "$f" ] || continue
        echo "----- last lines of $f"
        tail -n 25 "$f"
    done
}

# ---------------------------------------------------------------- munge
if [ ! -s "$MUNGE_KEY" ]; then
    mkdir -p /etc/munge
    chown munge:munge /etc/munge
    chmod 700 /etc/munge
    mungekey --create --keyfile="$MUNGE_KEY" 2>/dev/null ||
        dd if=/dev/urandom of="$MUNGE_KEY" bs=1024 count=1 status=none
    chown munge:munge "$MUNGE_KEY"
    chmod 400 "$MUNGE_KEY"
    CREATED_KEY=1
    step "munge: created $MUNGE_KEY (removed again at the end)"
fi
munge_works() { munge -n </dev/null 2>/dev/null | unmunge >/dev/null 2>&1; }
if munge_works; then
    step "munge: using the munged that is already running"
else
    if [ ! -d /run/munge ]; then
        mkdir -p /run/munge
        CREATED_MUNGE_RUN=1
    fi
    chown munge:munge /run/munge "$TMP/munge"
    chmod 755 /run/munge
    setpriv --reuid=munge --regid=munge --init-groups \
        munged --foreground --log-file="$TMP/munge/munged.log" \
        --pid-file="$TMP/munge/munged.pid" --seed-file="$TMP/munge/munged.seed" \
        >"$LOG/munged.out" 2>&1 &
    MUNGED_PID=$!
    for _ in $(seq 40); do
        munge_works && break
        kill -0 "$MUNGED_PID" 2>/dev/null || break
        sleep 0.25
    done
    munge_works || {
        show_logs "$LOG/munged.out" "$TMP/munge/munged.log"
        fail "munged did not come up"
    }
    step "munge: started munged (pid $MUNGED_PID)"
fi

# ---------------------------------------------------------------- slurm.conf
for port in $CTLD_PORT $SLURMD_PORT; do
    if ss -ltnH "sport = :$port" 2>/dev/null | grep -q .; then
        fail "TCP port $port is already in use; a Slurm of someone else's may be running"
    fi
done
HOST=$(hostname -s)
# slurmd -C prints this machine's real layout, e.g. "NodeName=vm CPUs=2 ... RealMemory=24105"
NODE_LINE=$(slurmd -C | head -n 1)
NODE_HW=${NODE_LINE#NodeName=* }
CPUS=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$NODE_LINE")
REAL_MEMORY_MB=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$NODE_LINE")
if [ -z "$CPUS" ] || [ -z "$REAL_MEMORY_MB" ]; then
    fail "cannot read CPUs/RealMemory from: $NODE_LINE"
fi
DEF_MEM_PER_CPU=1024
CAP_MB=$((REAL_MEMORY_MB / 2)) # two jobs fit side by side
mkdir -p /etc/slurm
sed -e "s|@MARKER@|$MARKER|" -e "s|@HOST@|$HOST|g" -e "s|@NODE_HW@|$NODE_HW|" \
    -e "s|@DEF_MEM_PER_CPU@|$DEF_MEM_PER_CPU|" \
    -e "s|@CTLD_PORT@|$CTLD_PORT|" -e "s|@SLURMD_PORT@|$SLURMD_PORT|" \
    -e "s|@STATE_DIR@|$TMP/state|g" "$HERE/slurm.conf.in" >"$TMP/slurm.conf"
printf '# %s\n# One fake GPU backed by /dev/null, so that --gpus=1 can be scheduled.\n%s\n' \
    "$MARKER" "Name=gpu File=/dev/null Count=1" >"$TMP/gres.conf"
WROTE_CONF=1
install -m 644 "$TMP/slurm.conf" "$CONF"
install -m 644 "$TMP/gres.conf" "$GRES_CONF"
step "versions: $(sinfo --version 2>/dev/null || true), $(munge --version 2>&1 | head -n 1 | cut -d' ' -f1)"
step "slurm.conf: node $HOST, $CPUS CPUs, $REAL_MEMORY_MB MB, 1 fake GPU -> $CONF"

# ---------------------------------------------------------------- daemons
slurmctld -D -i >"$LOG/slurmctld.out" 2>&1 &
CTLD_PID=$!
slurmd -D >"$LOG/slurmd.out" 2>&1 &
SLURMD_PID=$!
step "daemons: slurmctld (pid $CTLD_PID), slurmd (pid $SLURMD_PID) started"
state=""
for i in $(seq 120); do
    state=$(sinfo -h -N -n "$HOST" -o '%t' 2>/dev/null || true)
    [ "$state" = idle ] && break
    case "$state" in inval* | drain* | down*) [ "$i" -gt 20 ] && break ;; esac
    if ! kill -0 "$CTLD_PID" 2>/dev/null || ! kill -0 "$SLURMD_PID" 2>/dev/null; then
        break
    fi
    sleep 0.5
done
if [ "$state" != idle ]; then
    show_logs "$LOG/slurmctld.out" "$LOG/slurmctld.log" "$LOG/slurmd.out" "$LOG/slurmd.log"
    fail "node $HOST is not idle (state '${state:-none}')"
fi
step "sinfo: node $HOST idle in partition $PARTITION"
if ! out=$(timeout 60 srun --partition="$PARTITION" --mem=100 -t 1 hostname -s 2>&1); then
    show_logs "$LOG/slurmctld.log" "$LOG/slurmd.log"
    fail "srun smoke job failed: $out"
fi
step "srun: smoke job ran on $out"

# ---------------------------------------------------------------- workflow runs
copy_workflow() { # copy_workflow DEST
    local item
    mkdir -p "$1"
    for item in $COPY_ITEMS; do
        [ -e "$WORKFLOW_DIR/$item" ] && cp -a "$WORKFLOW_DIR/$item" "$1/"
    done
    return 0
}
# run_workflow DIR LOGFILE ARGS...: snakemake in DIR, in the background so that a signal to
# this script is handled at once (cleanup stops it first: snakemake then cancels its jobs).
run_workflow() {
    local dir=$1 logfile=$2 rc=0
    shift 2
    (cd "$dir" && exec timeout "$RUN_TIMEOUT" "$SNAKEMAKE" "$@") >"$logfile" 2>&1 &
    CHILD_PID=$!
    wait "$CHILD_PID" || rc=$?
    CHILD_PID=""
    return "$rc"
}
CONFIG_ARGS=()
if [ -n "$CONFIGFILE" ]; then
    CONFIG_ARGS=(--configfile "$CONFIGFILE")
    read -r -a overlays <<<"${KAGUYADEM_SLURM_OVERLAY-$HERE/deterministic.yaml}"
    CONFIG_ARGS+=("${overlays[@]}")
fi
copy_workflow "$TMP/run-slurm"
copy_workflow "$TMP/run-local"
"$PYTHON" "$HERE/make_test_profile.py" "$PROFILE" "$TMP/profile" --cap-mb "$CAP_MB" \
    >"$LOG/profile.txt"
step "profile: $PROFILE with mem_mb capped at $CAP_MB MB ($(wc -l <"$LOG/profile.txt") values lowered)"

WORKFLOW_NAME=$WORKFLOW_DIR
[ "$SELFTEST" = 1 ] && WORKFLOW_NAME="selftest workflow"
step "slurm run: $WORKFLOW_NAME ${CONFIGFILE:+on ${CONFIG_ARGS[*]:1} }through the profile"
start=$SECONDS
if ! run_workflow "$TMP/run-slurm" "$LOG/snakemake-slurm.log" \
    --workflow-profile "$TMP/profile" "${CONFIG_ARGS[@]}" \
    --jobs 2 --max-threads "$CPUS" \
    --slurm-init-seconds-before-status-checks 5 --slurm-no-account \
    --slurm-keep-successful-logs; then
    show_logs "$LOG/snakemake-slurm.log" \
        "$(grep -rlF 'Error in rule' "$TMP/run-slurm/.snakemake/slurm_logs" 2>/dev/null | head -n 1)"
    fail "workflow failed under Slurm (logs: $TMP/run-slurm/.snakemake/slurm_logs)"
fi
# Every job must have gone through Slurm and finished there: slurmctld still lists each one
# (MinJobAge=3600); TresPerJob/TresPerNode show GPU requests (--gpus / --gres).
n_submitted=$(grep -c 'has been submitted with SLURM jobid' "$LOG/snakemake-slurm.log" || true)
scontrol -o show job 2>/dev/null | grep "Partition=$PARTITION" | grep 'Comment=rule_' >"$LOG/jobs.txt" || true
n_jobs=$(wc -l <"$LOG/jobs.txt")
n_done=$(grep -c 'JobState=COMPLETED' "$LOG/jobs.txt" || true)
n_gpu=$(grep -cE 'TresPer(Job|Node)=[^ ]*gpu' "$LOG/jobs.txt" || true)
[ "$n_jobs" -gt 0 ] || fail "no Slurm job of the workflow found by scontrol"
[ "$n_jobs" = "$n_submitted" ] ||
    fail "snakemake submitted $n_submitted Slurm jobs, slurmctld lists $n_jobs"
[ "$n_jobs" = "$n_done" ] || {
    grep -o 'JobId=[0-9]* \|JobState=[A-Z_]* \|Comment=[^ ]* ' "$LOG/jobs.txt" | paste - - -
    fail "$((n_jobs - n_done)) of $n_jobs Slurm jobs did not complete (even if a retry did)"
}
step "slurm run: done in $((SECONDS - start)) s, $n_jobs Slurm jobs COMPLETED ($n_gpu of them with a GPU request)"

step "local run: same workflow with --cores 2"
start=$SECONDS
if ! run_workflow "$TMP/run-local" "$LOG/snakemake-local.log" "${CONFIG_ARGS[@]}" --cores 2; then
    show_logs "$LOG/snakemake-local.log"
    fail "workflow failed locally"
fi
step "local run: done in $((SECONDS - start)) s"

EXCLUDE_ARGS=()
read -r -a globs <<<"${KAGUYADEM_SLURM_EXCLUDE:-}" # read -a: no pathname expansion
for glob in "${globs[@]}"; do EXCLUDE_ARGS+=(--exclude "$glob"); done
read -r -a keys <<<"${KAGUYADEM_SLURM_IGNORE_KEYS:-}"
for key in "${keys[@]}"; do EXCLUDE_ARGS+=(--ignore-key "$key"); done
step "compare: results/ of the Slurm run vs the local run"
"$PYTHON" "$HERE/compare_outputs.py" "$TMP/run-slurm" "$TMP/run-local" "${EXCLUDE_ARGS[@]}" ||
    fail "outputs differ between the Slurm run and the local run"
