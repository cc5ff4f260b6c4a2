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
for s in 0 1 2; do
    mkdir -p results/policies/itd3-general-dense/seed_$s
    cp runs/itd3-general-dense-s$s/seed_$s/policy.json runs/itd3-general-dense-s$s/seed_$s/policy.npz \
        results/policies/itd3-general-dense/seed_$s/
    mkdir -p results/logs/itd3-general-dense/seed_$s
    cp runs/itd3-general-dense-s$s/seed_$s/config.json runs/itd3-general-dense-s$s/seed_$s/train_summary.json \
        results/logs/itd3-general-dense/seed_$s/
    gzip -9n -c runs/itd3-general-dense-s$s/seed_$s/eval.csv > results/logs/itd3-general-dense/seed_$s/eval.csv.gz
done
# each committed policy's check case (the paper case it lands best; as results/generalist-demos/commands.sh)
for p in results/policies/itd3-general-dense/seed_*/policy.json; do
    .venv/bin/python -c "import json, sys; from pathlib import Path; from parafoil_rl.experiments.reproduce import check_case
p = Path(sys.argv[1]); m = json.loads(p.read_text()); m['check_case'] = check_case(p.with_suffix(''), 'env1')
p.write_text(json.dumps(m, indent=1) + '\n')" "$p"
done
# Scored as the shipped recipe was: the held-out scenarios (calm) and zero-shot, the validation
# score over calm and moderate against the shipped generalist on the same validation flights.
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-dense --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-robust/seed_2 --out results/generalist-dense
