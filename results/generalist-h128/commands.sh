#!/bin/sh
# The generalist's recipe with a larger network (two hidden layers of 128 instead of 64), one seed,
# on core 1 beside other work on core 0 (2026-12-19). Run from the repo root.
set -e
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --episodes 20000 --seeds 0 --out runs/itd3-general-h128 --quiet
mkdir -p results/policies/itd3-general-h128/seed_0
cp runs/itd3-general-h128/seed_0/policy.json runs/itd3-general-h128/seed_0/policy.npz results/policies/itd3-general-h128/seed_0/
taskset -c 1 python benchmarks/generalist.py --model results/policies/itd3-general-h128 --ocp-scenarios 0 \
    --out results/generalist-h128/seed_0
# the check case a test flies (as results/generalist-demos/commands.sh)
python -c "import json, sys; from pathlib import Path; from parafoil_rl.experiments.reproduce import check_case
p = Path(sys.argv[1]); m = json.loads(p.read_text()); m['check_case'] = check_case(p.with_suffix(''), 'env1')
p.write_text(json.dumps(m, indent=1) + '\n')" results/policies/itd3-general-h128/seed_0/policy.json

# seeds 1 and 2 (2026-12-20), side by side, one per core (core 0 also ran the session's other work):
# about 55 min of wall time each
nice -n 5 taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --episodes 20000 --seeds 1 --out runs/itd3-general-h128 --quiet
nice -n 5 taskset -c 0 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
    --episodes 20000 --seeds 2 --out runs/itd3-general-h128 --quiet
# each seed's policy, logs and check case as for seed 0 above, then the three seeds scored together
# (the picked seed, 0, shipped as src/parafoil_rl/zoo/itd3-general; the OCP rows of results/generalist/
# are the same held-out starts and planner-independent)
taskset -c 1 python benchmarks/generalist.py --model results/policies/itd3-general-h128 --ocp-scenarios 0 \
    --ship /tmp/ship-h128 --out results/generalist-h128
