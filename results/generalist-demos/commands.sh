#!/bin/sh
# OCP demonstrations over the scenario distribution, then the generalist's recipe with them in
# its replay buffer (one seed; core 1, the other core busy with other work). Run from the repo root.
set -e
taskset -c 1 parafoil-rl demonstrations --ranges default --count 200 --starts 3 --seed 11 \
    --out results/demonstrations/general-s11 --quiet
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default \
    --set demonstrations=results/demonstrations/general-s11 --episodes 20000 --seeds 0 \
    --out runs/itd3-general-demos --quiet
# the held-out benchmark (no OCP rows: the OCP's were measured with the shipped generalist)
taskset -c 1 python benchmarks/generalist.py --model results/policies/itd3-general-demos --ocp-scenarios 0 \
    --out results/generalist-demos/seed_0
# a second seed of the same recipe
taskset -c 1 parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default \
    --set demonstrations=results/demonstrations/general-s11 --episodes 20000 --seeds 1 \
    --out runs/itd3-general-demos --quiet
# the two seeds' benchmark, and each committed policy's check case (the paper case it lands best)
taskset -c 1 python benchmarks/generalist.py --model results/policies/itd3-general-demos --ocp-scenarios 0 \
    --out results/generalist-demos/seeds_0_1
for p in results/policies/itd3-general-demos/seed_*/policy.json; do
    python -c "import json, sys; from pathlib import Path; from parafoil_rl.experiments.reproduce import check_case
p = Path(sys.argv[1]); m = json.loads(p.read_text()); m['check_case'] = check_case(p.with_suffix(''), 'env1')
p.write_text(json.dumps(m, indent=1) + '\n')" "$p"
done
