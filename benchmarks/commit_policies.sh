#!/usr/bin/env bash
# Commit the seeds of a generalist run as results/ keeps them: each seed's final policy with the
# paper case it lands best recorded as its check case (a test flies it again), and its logs
# (config, summary, the evaluation log gzipped). Never the replay buffer or the checkpoints.
#
#   bash benchmarks/commit_policies.sh GROUP RUNS_PREFIX SEED...
#   bash benchmarks/commit_policies.sh itd3-general-dense runs/itd3-general-dense-s 0 1 2
#     runs/itd3-general-dense-s0/seed_0/ -> results/policies/itd3-general-dense/seed_0/, results/logs/...
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 3 ] || { echo "usage: commit_policies.sh GROUP RUNS_PREFIX SEED..." >&2; exit 2; }
group=$1 prefix=$2
shift 2
for s in "$@"; do
    run="$prefix$s/seed_$s" policy="results/policies/$group/seed_$s" logs="results/logs/$group/seed_$s"
    mkdir -p "$policy" "$logs"
    cp "$run/policy.json" "$run/policy.npz" "$policy/"
    cp "$run/config.json" "$run/train_summary.json" "$logs/"
    gzip -9n -c "$run/eval.csv" >"$logs/eval.csv.gz"
    .venv/bin/python -c "import json, sys; from pathlib import Path; from parafoil_rl.experiments.reproduce import check_case
p = Path(sys.argv[1]); m = json.loads(p.read_text()); m['check_case'] = check_case(p.with_suffix(''), 'env1')
p.write_text(json.dumps(m, indent=1) + '\n')" "$policy/policy.json"
done
