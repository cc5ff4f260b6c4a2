#!/bin/sh
# The generalist's recipe (128 x 128, 20000 episodes on the scenario distribution) trained under
# the moderate disturbance scaled per flight by a level drawn in (0, 2): domain randomization over
# the disturbance levels, the one change. One seed, pinned to core 1 (2026-12-20). From the repo root.
set -e
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds 0 --out runs/itd3-general-robust --quiet
mkdir -p results/policies/itd3-general-robust/seed_0
cp runs/itd3-general-robust/seed_0/policy.json runs/itd3-general-robust/seed_0/policy.npz results/policies/itd3-general-robust/seed_0/
taskset -c 1 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-robust --ocp-scenarios 0 \
    --out results/generalist-robust
taskset -c 1 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-robust/seed_0 \
    --conditions moderate moderate_shielded --out results/generalist-robust
