#!/bin/sh
# The generalist's recipe (128 x 128, 20000 episodes on the scenario distribution) trained under
# the moderate disturbance scaled per flight by a level drawn in (0, 2): domain randomization over
# the disturbance levels, the one change. From the repo root.
# Seed 0 pinned to core 1 (2026-12-20, alone on its core); seeds 1 and 2 side by side, one per core
# (2026-12-20, with short test runs at nice 19 beside them).
set -e
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds 0 --out runs/itd3-general-robust --quiet
for s in 1 2; do
    taskset -c $((s - 1)) parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default \
        --set "hidden=[128, 128]" --disturbance moderate --disturbance-levels 0 2 --episodes 20000 --seeds $s \
        --out runs/itd3-general-robust-s$s --quiet &
done
wait
mkdir -p results/policies/itd3-general-robust/seed_0 results/policies/itd3-general-robust/seed_1 \
    results/policies/itd3-general-robust/seed_2
cp runs/itd3-general-robust/seed_0/policy.json runs/itd3-general-robust/seed_0/policy.npz results/policies/itd3-general-robust/seed_0/
for s in 1 2; do
    cp runs/itd3-general-robust-s$s/seed_$s/policy.json runs/itd3-general-robust-s$s/seed_$s/policy.npz \
        results/policies/itd3-general-robust/seed_$s/
done
# Every seed on the held-out scenarios (calm) and zero-shot; the seed picked on validation in calm air
# and in moderate wind (the mean of LR10 - 2 x avoidable crashes over the two), against the planner
# shipped before on the same validation flights; shipped only if it scores higher.
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-robust --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-h128/seed_0 --ship /tmp/ship-robust --out results/generalist-robust
# The picked seed (2) shielded and in moderate wind on the held-out scenarios, beside the MPC on the
# same 100 flights (its rows reused from the earlier run on those flights: the MPC does not depend on
# the generalist), and one robust-shield decision timed.
M=results/policies/itd3-general-robust/seed_2
O=results/generalist-robust/shipped
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model $M --out $O --conditions calm calm_shielded moderate moderate_shielded
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model $M --out $O --mpc 20 5 --mpc-from results/generalist-h128/conditions.json
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model $M --out $O --timing-only --conditions moderate_shielded
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model $M --out $O --conditions strong strong_shielded
