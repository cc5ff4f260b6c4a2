"""The committed run logs: stored gzipped, read as if plain, and the committed results/ stays small.

`files.open_text` reads `episodes.csv` or, when only that is there, `episodes.csv.gz`;
`reproduce.compact_log` writes the committed copy (floats at 6 significant digits, gzipped with
deterministic bytes). The tracked results/ tree must stay under 30 MB (docs/results.md).
"""

from __future__ import annotations

import csv
import gzip
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from parafoil_rl.experiments import plots, reproduce
from parafoil_rl.files import open_text

ROOT = Path(__file__).resolve().parents[2]
RESULTS_LIMIT_BYTES = 30 * 1024 * 1024

HEADER = ["episode", "step", "return", "length", "outcome", "landing_error", "sigma_mean", "start_x", "wall_s"]


def _write_log(folder: Path, n: int = 50) -> Path:
    """A run folder with an episodes.csv as a run writes it (float32 values at full float64 repr)."""
    rng = np.random.default_rng(0)
    folder.mkdir(parents=True)
    with (folder / "episodes.csv").open("w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(HEADER)
        step = 0
        for i in range(n):
            length = int(rng.integers(20, 140))
            step += length
            ret, err, sig, x = (float(np.float32(v)) for v in rng.normal([0, 20, 1, 400], [80, 10, 0.5, 200]))
            landed = i % 3 != 0
            w.writerow(
                [i + 1, step, ret, length, "landed" if landed else "crashed", err if landed else "nan", sig, x, 12.5]
            )
    return folder


def _rows(path: Path) -> list[list[str]]:
    with open_text(path, newline="") as f:
        return list(csv.reader(f))


def test_a_gzipped_log_reads_as_the_plain_one(tmp_path):
    plain = _write_log(tmp_path / "plain")
    gz = tmp_path / "gz"
    gz.mkdir()
    (gz / "episodes.csv.gz").write_bytes(gzip.compress((plain / "episodes.csv").read_bytes(), mtime=0))
    assert not (gz / "episodes.csv").exists()
    assert _rows(gz / "episodes.csv") == _rows(plain / "episodes.csv")  # asked by the plain name
    assert _rows(gz / "episodes.csv.gz") == _rows(plain / "episodes.csv")  # or by its own
    assert np.array_equal(plots.read_returns(gz), plots.read_returns(plain))
    # a plain file beside a gzipped one wins (a live run folder is read as before)
    (gz / "episodes.csv").write_text(",".join(HEADER) + "\n")
    assert _rows(gz / "episodes.csv") == [HEADER]


def test_compact_log_keeps_every_row_to_six_digits_and_is_deterministic(tmp_path):
    plain = _write_log(tmp_path / "run")
    a, b = tmp_path / "a" / "episodes.csv.gz", tmp_path / "b" / "episodes.csv.gz"
    reproduce.compact_log(plain / "episodes.csv", a)
    reproduce.compact_log(plain / "episodes.csv", b)
    assert a.read_bytes() == b.read_bytes()  # no time or name in the gzip header
    assert a.stat().st_size < 0.5 * (plain / "episodes.csv").stat().st_size
    full, cut = _rows(plain / "episodes.csv"), _rows(a.with_suffix(""))
    assert len(cut) == len(full) and cut[0] == full[0] == HEADER
    for row_full, row_cut in zip(full[1:], cut[1:]):
        for name, v, w in zip(HEADER, row_full, row_cut):
            if "." in v and v != "nan":
                assert float(w) == pytest.approx(float(v), rel=5e-6), name
                assert len(w.replace("-", "").replace(".", "").lstrip("0")) <= reproduce.LOG_DIGITS, w
            else:  # integers, outcomes, nan: as written
                assert w == v, name
    assert np.allclose(plots.read_returns(a.parent), plots.read_returns(plain), rtol=5e-6)


def test_a_missing_log_names_its_path(tmp_path):
    run = tmp_path / "runs" / "itd3-env1" / "seed_0"
    run.mkdir(parents=True)
    with pytest.raises(FileNotFoundError) as exc:
        open_text(run / "episodes.csv")
    assert str(run / "episodes.csv") in str(exc.value) and "episodes.csv.gz" in str(exc.value)
    with pytest.raises(FileNotFoundError, match="seed_0"):
        plots.read_returns(run)


def test_copy_logs_writes_the_compact_log_and_removes_an_older_plain_copy(tmp_path):
    g = reproduce.Group("itd3-env1", "itd3", "env1", (0,))
    runs, out = tmp_path / "runs", tmp_path / "out"
    _write_log(runs / "itd3-env1" / "seed_0")
    old = out / "logs" / "itd3-env1" / "seed_0"
    old.mkdir(parents=True)
    (old / "episodes.csv").write_text("stale\n")
    reproduce._copy_logs(g, runs, out)
    assert not (old / "episodes.csv").exists() and (old / "episodes.csv.gz").is_file()
    assert len(plots.read_returns(old)) == 50


def _tracked_results() -> list[str]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    out = subprocess.run(["git", "ls-files", "-z", "results"], cwd=ROOT, capture_output=True, check=True).stdout
    return [p for p in out.decode().split("\0") if p]


def test_the_committed_results_stay_under_30_mb():
    files = _tracked_results()
    sizes = {p: (ROOT / p).stat().st_size for p in files if (ROOT / p).is_file()}
    total = sum(sizes.values())
    largest = ", ".join(f"{p} {s / 1e6:.1f} MB" for p, s in sorted(sizes.items(), key=lambda kv: -kv[1])[:5])
    assert total < RESULTS_LIMIT_BYTES, f"tracked results/ is {total / 2**20:.1f} MiB (limit 30); largest: {largest}"
    plain = [p for p in files if p.endswith(".csv")]
    assert not plain, f"commit run logs gzipped (reproduce.compact_log / gzip -9n), not {plain[:3]}"


def test_the_figure_logs_are_committed():
    """Figs 8 and 9 (docs/results.md) regenerate from the committed logs of the seeds they plot."""
    tracked = set(_tracked_results())
    for root in ("results", "results/paper"):
        for sc in ("env1", "env2"):
            for algo in ("ddpg", "td3", "itd3"):
                r = json.loads((ROOT / root / "eval" / f"{algo}-{sc}.json").read_text())
                for run_dir in r["run_dirs"]:
                    log = f"{root}/logs/{algo}-{sc}/{Path(run_dir).name}/episodes.csv.gz"
                    assert log in tracked, log
            best = ROOT / root / "logs" / f"itd3-{sc}" / Path(r["best_model"]).name / "episodes.csv"
            with open_text(best) as f:
                header = f.readline().strip().split(",")
            assert {"episode", "return", "start_x", "start_y"} <= set(header), best
