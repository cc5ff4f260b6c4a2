#!/usr/bin/env bash
# The demo as a newcomer waits for it: `parafoil-rl demo --quiet` with an empty compile cache
# ("cold"), then again with that cache kept ("warm"), wall and CPU seconds (user + system of the
# demo and its worker processes); with BASELINE=REF the same two runs of commit REF (a temporary
# git worktree, the same venv) interleaved with ours: this cold, REF cold, this warm, REF warm.
# Run it with nothing else on the machine. Linux (it reads /proc for the machine and the load).
#
#   bash benchmarks/demo_latency.sh                       # this checkout only
#   BASELINE=e825c99 bash benchmarks/demo_latency.sh      # side by side -> results/bench/demo_time.txt
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
WORK=$(mktemp -d)
cleanup() {
    if [ -n "${BASELINE:-}" ]; then
        git -C "$ROOT" worktree remove --force "$WORK/base" 2>/dev/null || true
        git -C "$ROOT" worktree prune
    fi
    rm -rf "$WORK"
}
trap cleanup EXIT
names=(this) paths=("")
if [ -n "${BASELINE:-}" ]; then
    ref=$(git -C "$ROOT" rev-parse --short "$BASELINE^{commit}" 2>/dev/null) ||
        { echo "demo_latency.sh: BASELINE=$BASELINE is not a commit of this repository" >&2; exit 2; }
    git -C "$ROOT" worktree add --detach "$WORK/base" "$ref" >/dev/null
    names+=("$ref") paths+=("$WORK/base/src")
fi
TIMEFORMAT='%R %U %S'  # bash's own `time`: wall, then user and system CPU of the waited-for children
{
    dirty=$(git -C "$ROOT" diff --quiet HEAD || echo " (uncommitted changes)")
    echo "# benchmarks/demo_latency.sh, $(date -u +%Y-%m-%d), $(git -C "$ROOT" rev-parse --short HEAD)$dirty, baseline ${ref:-none}"
    echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores; load before: $(cut -d' ' -f1-3 /proc/loadavg)"
    for run in cold warm; do
        for i in "${!names[@]}"; do
            name=${names[$i]} log="$WORK/log-$i-$run"
            mkdir -p "$WORK/cache-$i"
            # the cache this run may use is its own folder alone (no override from the caller's shell)
            if ! { time env -u JAX_COMPILATION_CACHE_DIR -u PARAFOIL_NO_JAX_CACHE -u PARAFOIL_NO_PROGRAM_CACHE \
                XDG_CACHE_HOME="$WORK/cache-$i" PYTHONPATH="${paths[$i]}" \
                "$ROOT/.venv/bin/parafoil-rl" demo --quiet --out "$WORK/report-$i-$run" >"$log" 2>&1; } 2>"$WORK/t"; then
                echo "demo_latency.sh: the $run demo of $name failed; its last lines:" >&2
                tail -5 "$log" >&2
                exit 1
            fi
            read -r wall user sys <"$WORK/t"
            echo "$name $run: $wall s wall, $(awk "BEGIN { print $user + $sys }") s CPU"
        done
    done
    echo "# load after: $(cut -d' ' -f1-3 /proc/loadavg)"
} | tee "$WORK/out"
mkdir -p results/bench
mv "$WORK/out" results/bench/demo_time.txt  # only a complete table replaces the last one
