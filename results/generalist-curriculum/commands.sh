#!/bin/sh
# Lever: the shipped generalist recipe at 20000 episodes (128 x 128 on the scenario distribution,
# trained under the moderate disturbance scaled per flight by a level drawn in (0, 2)) with one
# change: a curriculum from sparse to dense layouts (--set zones_curriculum=0.5: the training
# layouts' zone-count weights move linearly from only open layouts, 0 zones, at the first episode
# to the shipped uniform 0..6 at episode 10000, and stay there), against the recipe's three seeds
# at 20000 episodes (results/generalist-robust).
# From the repo root. 2026-12-25: seed 1 on core 1 while core 0 scored the prioritized-replay
# lever, then seed 0 on core 0 beside it.
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --set zones_curriculum=0.5 --seeds 1 \
    --out runs/itd3-general-curriculum-s1 --quiet &
# (after the scoring on core 0 finished)
taskset -c 0 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --set zones_curriculum=0.5 --seeds 0 \
    --out runs/itd3-general-curriculum-s0 --quiet
wait
bash benchmarks/commit_policies.sh itd3-general-curriculum runs/itd3-general-curriculum-s 0 1
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-curriculum --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline itd3-general --out results/generalist-curriculum
gzip -9n results/generalist-curriculum/generalist.json
