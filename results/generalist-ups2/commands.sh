#!/bin/sh
# Lever: the shipped generalist recipe (128 x 128, 20000 episodes on the scenario distribution,
# trained under the moderate disturbance scaled per flight by a level drawn in (0, 2)) with one
# change: two gradient updates per environment step (updates_per_step = 2) instead of one. The
# same episodes and environment steps, about twice the CPU. From the repo root.
# 2026-12-24: seeds 0 and 1 side by side, one per core, nothing else heavy running.
set -e
for s in 0 1; do
    taskset -c $s parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
        --set updates_per_step=2 --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds $s \
        --out runs/itd3-general-ups2-s$s --quiet &
done
wait
# each seed's policy with its check case, and its logs
bash benchmarks/commit_policies.sh itd3-general-ups2 runs/itd3-general-ups2-s 0 1
# Scored as the shipped recipe was (the held-out scenarios, zero-shot, validation over calm and moderate).
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-ups2 --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-robust/seed_2 --out results/generalist-ups2
