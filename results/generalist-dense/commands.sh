#!/bin/sh
# Lever: the shipped generalist recipe (128 x 128, 20000 episodes on the scenario distribution,
# trained under the moderate disturbance scaled per flight by a level drawn in (0, 2)) with one
# change: the training scenarios' zone count k in 0..6 drawn with weight k + 1
# (results/generalist-dense/ranges-dense.toml) instead of uniformly. From the repo root.
# 2026-12-24: seeds 0 and 1 side by side, one per core, nothing else heavy running; seed 2 after.
set -e
R=results/generalist-dense/ranges-dense.toml
for s in 0 1; do
    taskset -c $s parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=$R --set "hidden=[128, 128]" \
        --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds $s --out runs/itd3-general-dense-s$s --quiet &
done
wait
taskset -c 0 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=$R --set "hidden=[128, 128]" \
    --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds 2 --out runs/itd3-general-dense-s2 --quiet
# each seed's policy with its check case, and its logs
bash benchmarks/commit_policies.sh itd3-general-dense runs/itd3-general-dense-s 0 1 2
# Scored as the shipped recipe was: the held-out scenarios (calm) and zero-shot, the validation
# score over calm and moderate against the shipped generalist on the same validation flights.
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-dense --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-robust/seed_2 --out results/generalist-dense
