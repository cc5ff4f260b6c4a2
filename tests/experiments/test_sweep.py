"""Multi-seed sweeps: the local pool and Ray run the same task and leave the same run folders."""

import csv
import json

import numpy as np
import pytest

from parafoil_rl.app import cli
from parafoil_rl.experiments.sweeps import Job, run_jobs

TINY = ["--set", "warmup_steps=64", "--set", "batch_size=32", "--set", "buffer_size=1000", "--set", "hidden=[8,8]"]


def _sweep(out, *extra):
    args = ["train", "--algo", "td3", "--seeds", "0", "1", "--episodes", "4", "--out", str(out), "--quiet"]
    args += ["--eval-every", "0"]  # not what this test compares
    return cli.main(args + TINY + list(extra))


def _deterministic_view(run_dir):
    """What must agree between two runs of one seed: the file layout (TensorBoard event names hold a
    timestamp), the policy arrays, and the episode log without its wall-clock column."""
    files = sorted(
        str(p.relative_to(run_dir)) if p.parent.name != "tb" else "tb/events" for p in run_dir.rglob("*") if p.is_file()
    )
    with np.load(run_dir / "policy.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    with open(run_dir / "episodes.csv") as f:
        wall_clock = ("wall_s", "chunk_steps_per_s", "steps_per_s")
        rows = [{k: v for k, v in row.items() if k not in wall_clock} for row in csv.DictReader(f)]
    return files, arrays, rows


def test_ray_sweep_matches_the_local_pool(tmp_path):
    ray = pytest.importorskip("ray")
    assert _sweep(tmp_path / "local", "--workers", "2") == 0
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert _sweep(tmp_path / "ray", "--ray") == 0
    finally:
        ray.shutdown()
    for seed in (0, 1):
        local = _deterministic_view(tmp_path / "local" / f"seed_{seed}")
        remote = _deterministic_view(tmp_path / "ray" / f"seed_{seed}")
        assert local[0] == remote[0] and "checkpoint/state.json" in local[0]
        assert local[1].keys() == remote[1].keys()
        for k in local[1]:
            np.testing.assert_array_equal(local[1][k], remote[1][k])
        assert local[2] == remote[2] and len(local[2]) == 4
        summary = json.loads((tmp_path / "ray" / f"seed_{seed}" / "train_summary.json").read_text())
        assert summary["episodes"] == 4 and summary["steps"] > 64  # past the warm-up: the nets were updated
    # the two seeds differ (the comparison above is not trivially true)
    a = _deterministic_view(tmp_path / "local" / "seed_0")[1]
    b = _deterministic_view(tmp_path / "local" / "seed_1")[1]
    assert any(not np.array_equal(a[k], b[k]) for k in a)


def test_local_pool_reports_failures_with_their_log(tmp_path):
    import sys

    bad = Job("bad", [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"], tmp_path / "bad", 1)
    good = Job("good", [sys.executable, "-c", "print('fine')"], tmp_path / "good", 1)
    failed = run_jobs([bad, good], workers=2, progress=False)
    assert failed == [bad]
    assert "boom" in (tmp_path / "bad" / "train.log").read_text()
    assert "fine" in (tmp_path / "good" / "train.log").read_text()


def test_ray_flag_needs_seeds(capsys):
    assert cli.main(["train", "--ray", "--episodes", "1"]) == 2
    assert "--seeds" in capsys.readouterr().err
