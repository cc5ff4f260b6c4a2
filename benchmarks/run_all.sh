#!/usr/bin/env bash
# Rerun every speed benchmark that docs/benchmarks.md quotes, one after another, each pinned to
# one core. Run it on a quiet machine (nothing else on the cores): the scripts record the load.
#
#   bash benchmarks/run_all.sh            # from the repository root, after `make test` set up .venv
#
# The scripts with --write rewrite their own section of docs/benchmarks.md (or results/bench/);
# the others print their table and write JSON under results/bench/ for the docs to quote.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
PIN="taskset -c 0"
mkdir -p results/bench
uptime
$PIN $PY benchmarks/env_speed.py --write
$PIN $PY benchmarks/gym_vector_speed.py --write
$PIN $PY benchmarks/shield_latency.py | tee results/bench/shield_latency.txt
$PIN $PY benchmarks/shield_wind.py | tee results/bench/shield_wind.txt
$PIN $PY benchmarks/onnx_latency.py --write
$PIN $PY benchmarks/train_speed.py --json results/bench/train_speed.json
$PY benchmarks/command_latency.py --baseline "${BASELINE:-HEAD~1}" --write   # unpinned: the commands as a user runs them
uptime
