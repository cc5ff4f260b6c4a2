#!/bin/sh
# Lever: the shipped generalist recipe (128 x 128 on the scenario distribution, trained under the
# moderate disturbance scaled per flight by a level drawn in (0, 2)) with one change: 40000
# episodes instead of 20000, at one update per environment step. Twice the steps and updates at the
# same replay ratio (the exploration noise decays over the whole run, as in the recipe). Against
# the two-updates-per-step lever, this separates the number of updates from the replay ratio.
# From the repo root. 2026-12-24: seeds 0 and 1 side by side, one per core, nothing else heavy.
set -e
for s in 0 1; do
    taskset -c $s parafoil-rl train --algo itd3 --scenario env1 --set scenario_ranges=default --set "hidden=[128, 128]" \
        --disturbance moderate --disturbance-levels 0 2 --episodes 40000 --seeds $s \
        --out runs/itd3-general-long-s$s --quiet &
done
wait
# each seed's policy with its check case, and its logs
bash benchmarks/commit_policies.sh itd3-general-long runs/itd3-general-long-s 0 1
# Scored as the shipped recipe was (the held-out scenarios, zero-shot, validation over calm and moderate).
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model results/policies/itd3-general-long --ocp-scenarios 0 \
    --val-conditions calm moderate --baseline results/policies/itd3-general-robust/seed_2 --out results/generalist-long
gzip -9n results/generalist-long/generalist.json   # 209 kB -> 20 kB; the docs tests read it gzipped
# The seed picked on validation (1) on the held-out scenarios calm, shielded and in moderate wind,
# toward shipping it (core 1, while other work ran on core 0).
M=results/policies/itd3-general-long/seed_1 O=results/generalist-long/picked
taskset -c 1 .venv/bin/python benchmarks/generalist.py --model $M --out $O --conditions calm calm_shielded moderate moderate_shielded
taskset -c 1 .venv/bin/python benchmarks/generalist.py --model $M --out $O --mpc 20 5 --mpc-from results/generalist-h128/conditions.json
gzip -9n results/generalist-long/picked/conditions.json   # the docs tests read it gzipped
# Shipped (2026-12-24): the shipped itd3-general kept as itd3-general-v3 (the same weights, its
# manifest's shipped_name), then seed 1 shipped as itd3-general by the benchmark's own ship step.
.venv/bin/python - <<'PY'
import json, sys
from pathlib import Path
sys.path.insert(0, "benchmarks")
import generalist
from parafoil_rl.files import open_text
from parafoil_rl.policy import checkpoint as ckpt
from parafoil_rl.policy.store import load_planner
zoo = Path("src/parafoil_rl/zoo")
old = load_planner(str(zoo / "itd3-general"))
kept = {k: v for k, v in old.manifest.items() if k not in ("arrays", "sha256", "arrays_sha256")}
ckpt.save(zoo / "itd3-general-v3" / "policy", old.params, dict(kept, shipped_name="itd3-general-v3"))
with open_text(Path("results/generalist-long/generalist.json")) as f:
    generalist.ship("results/policies/itd3-general-long/seed_1", 1, json.load(f), zoo)
PY
# The shipped generalist on the robust-shield cells (docs/shield.md), as the earlier ones were.
taskset -c 1 .venv/bin/python benchmarks/robust_shield.py --tests 1000 --seed 2026 --planners itd3-general \
    --out results/robust-shield/general-long
# CPU per decision, side by side on one VM (2026-12-25, quiet, pinned to core 0, one after the other):
# the shipped generalist's decision through the robust shield, then the MPC's solves on 10 moderate
# flights (2 held-out scenarios x 5 starts) of the same benchmark.
O=results/generalist-long/picked/timing
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model itd3-general --out $O --timing-only --conditions moderate_shielded
taskset -c 0 .venv/bin/python benchmarks/generalist.py --model itd3-general --out $O --mpc 2 5
