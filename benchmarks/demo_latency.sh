#!/usr/bin/env bash
# The demo as a newcomer waits for it: `parafoil-rl demo --quiet` with an empty compile cache
# ("cold"), then again with that cache kept ("warm"), wall and CPU seconds; with BASELINE=REF the
# same two runs of commit REF (a temporary git worktree, the same venv) interleaved with ours:
# this cold, REF cold, this warm, REF warm. Run it with nothing else on the machine.
#
#   bash benchmarks/demo_latency.sh                       # this checkout only
#   BASELINE=e825c99 bash benchmarks/demo_latency.sh      # side by side -> results/bench/demo_time.txt
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
WORK=$(mktemp -d)
cleanup() {
    if [ -n "${BASELINE:-}" ]; then git -C "$ROOT" worktree remove --force "$WORK/base" 2>/dev/null || true; fi
    rm -rf "$WORK"
}
trap cleanup EXIT
sources=("this:")
if [ -n "${BASELINE:-}" ]; then
    git -C "$ROOT" worktree add --detach "$WORK/base" "$BASELINE" >/dev/null 2>&1
    sources+=("$BASELINE:$WORK/base/src")
fi
{
    echo "# benchmarks/demo_latency.sh, $(date -u +%Y-%m-%d), $(git -C "$ROOT" rev-parse --short HEAD)$(git -C "$ROOT" diff --quiet || echo ' (uncommitted changes)'), baseline ${BASELINE:-none}"
    echo "# $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs), $(nproc) cores; load before: $(cut -d' ' -f1-3 /proc/loadavg)"
    for run in cold warm; do
        for src in "${sources[@]}"; do
            name=${src%%:*} path=${src#*:}
            mkdir -p "$WORK/cache-$name"
            /usr/bin/time -o "$WORK/t" -f "%e %U %S" env XDG_CACHE_HOME="$WORK/cache-$name" PYTHONPATH="$path" \
                "$ROOT/.venv/bin/parafoil-rl" demo --quiet --out "$WORK/report-$name-$run" >/dev/null 2>&1
            read -r wall user sys <"$WORK/t"
            echo "$name $run: $wall s wall, $(awk "BEGIN { print $user + $sys }") s CPU"
        done
    done
    echo "# load after: $(cut -d' ' -f1-3 /proc/loadavg)"
} | tee results/bench/demo_time.txt
