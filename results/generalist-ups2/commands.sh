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
for s in 0 1; do
    mkdir -p results/policies/itd3-general-ups2/seed_$s results/logs/itd3-general-ups2/seed_$s
    cp runs/itd3-general-ups2-s$s/seed_$s/policy.json runs/itd3-general-ups2-s$s/seed_$s/policy.npz \
        results/policies/itd3-general-ups2/seed_$s/
    cp runs/itd3-general-ups2-s$s/seed_$s/config.json runs/itd3-general-ups2-s$s/seed_$s/train_summary.json \
        results/logs/itd3-general-ups2/seed_$s/
    gzip -9n -c runs/itd3-general-ups2-s$s/seed_$s/eval.csv > results/logs/itd3-general-ups2/seed_$s/eval.csv.gz
done
# each committed policy's check case (the paper case it lands best; as results/generalist-demos/commands.sh)
for p in results/policies/itd3-general-ups2/seed_*/policy.json; do
    .venv/bin/python -c "import json, sys; from pathlib import Path; from parafoil_rl.experiments.reproduce import check_case
p = Path(sys.argv[1]); m = json.loads(p.read_text()); m['check_case'] = check_case(p.with_suffix(''), 'env1')
p.write_text(json.dumps(m, indent=1) + '\n')" "$p"
done
# Scored as the shipped recipe was (the held-out scenarios, zero-shot, validation over calm and moderate).
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-ups2 --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-robust/seed_2 --out results/generalist-ups2
