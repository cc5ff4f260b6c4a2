#!/bin/sh
# Lever: the shipped generalist recipe at 20000 episodes (128 x 128 on the scenario distribution,
# trained under the moderate disturbance scaled per flight by a level drawn in (0, 2)) with one
# change: prioritized replay (learn/priorities.py; alpha 0.6, beta 0.4 -> 1, eps 1e-3), against
# the recipe's three seeds at 20000 episodes (results/generalist-robust).
# From the repo root. 2026-12-25: seeds 0 and 1 side by side, one per core, nothing else heavy.
set -e
for s in 0 1; do
    taskset -c $s parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
        --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --set prioritized_replay=true --seeds $s \
        --out runs/itd3-general-per-s$s --quiet &
done
wait
# each seed's policy with its check case, and its logs
bash benchmarks/commit_policies.sh itd3-general-per runs/itd3-general-per-s 0 1
# Scored as the shipped recipe was (the held-out scenarios, zero-shot, validation over calm and moderate).
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-per --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline itd3-general --out results/generalist-per
gzip -9n results/generalist-per/generalist.json
