"""Reliability campaign: kill -9 a short training run at many instants, resume, compare.

    python benchmarks/reliability.py kill --random 24 --out /tmp/kill     # plus every rename point
    python benchmarks/reliability.py inputs --out /tmp/inputs             # malformed / extreme inputs
    python benchmarks/reliability.py nan                                  # NaN in weights, actions, states

`kill`: an unbroken reference run, then for each instant a run killed with SIGKILL (at a random
time, or through the fault hook `PARAFOIL_FAULT_AT` between two renames of a checkpoint), resumed
with `train --resume` (started again with `train --out` when it died before its first
checkpoint) until it finishes; its final policy, training state and episode log (less the wall
clock columns) must equal the reference's bit for bit. The figures go in docs/reliability.md.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

OPEN = """name = "open"
[area]
x_min = 0.0
x_max = 400.0
y_min = 0.0
y_max = 400.0
[start]
altitude = 120.0
[target]
x = 200.0
y = 200.0
"""
TRAIN = [
    "--algo", "td3", "--episodes", "48", "--seed", "3", "--set", "warmup_steps=200", "--set", "buffer_size=4000",
    "--set", "batch_size=32", "--set", "hidden=[16,16]", "--checkpoint-every", "4", "--chunk-steps", "64",
    "--eval-every", "0", "--no-progress",
]  # fmt: skip
POINTS = [
    f"{when}-rename:{name}"
    for name in ("state.npz", "state.json", "policy.npz", "policy.json", "config.json", "train_summary.json")
    for when in ("before", "after")
]
WALL_COLUMNS = ("wall_s", "steps_per_s")


def cli(args: list[str], env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "parafoil_rl.app.cli", *args],
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def fingerprint(run: Path) -> dict[str, str]:
    """SHA-256 of the arrays of the final policy and state, and of the log less its clock columns."""
    out = {}
    for stem in ("policy", "checkpoint/state"):
        with np.load(run / f"{stem}.npz", allow_pickle=False) as z:
            h = hashlib.sha256()
            for k in sorted(z.files):
                if k != "__manifest__":
                    h.update(k.encode() + z[k].tobytes())
            out[stem] = h.hexdigest()
    rows = list(csv.DictReader((run / "episodes.csv").open()))
    text = io.StringIO()
    for r in rows:
        text.write(",".join(v for k, v in r.items() if k not in WALL_COLUMNS) + "\n")
    out["episodes.csv"] = hashlib.sha256(text.getvalue().encode()).hexdigest()
    out["rows"] = str(len(rows))
    return out


def finish(run: Path, scenario: Path, log: list[str]) -> None:
    """Resume (or restart, if it never checkpointed) until the run is complete."""
    for _ in range(5):
        if (run / "train_summary.json").exists() and json.loads((run / "train_summary.json").read_text())[
            "episodes"
        ] == 48:
            return
        has_ckpt = (run / "checkpoint" / "state.json").exists() or (run / "checkpoint" / "state.npz").exists()
        if has_ckpt:
            r = cli(["train", "--resume", str(run), "--no-progress"])
            log.append(f"resume rc={r.returncode}")
        else:
            r = cli(["train", "--scenario", str(scenario), "--out", str(run), *TRAIN])
            log.append(f"restart rc={r.returncode}")
        if r.returncode not in (0,):
            log.append(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "")
    raise RuntimeError(f"{run}: not finished after 5 tries: {log}")


def kill_campaign(out: Path, n_random: int, seed: int) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "open.toml"
    scenario.write_text(OPEN)
    ref = out / "reference"
    shutil.rmtree(ref, ignore_errors=True)
    t0 = time.perf_counter()
    r = cli(["train", "--scenario", str(scenario), "--out", str(ref), *TRAIN])
    ref_s = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(r.stderr)
    want = fingerprint(ref)
    rng = random.Random(seed)
    once = ("config.json", "train_summary.json")  # written once per process
    cases = [("fault", p, 1 if p.endswith(once) else 1 + rng.randrange(12)) for p in POINTS] + [
        ("random", None, rng.uniform(0.5, ref_s)) for _ in range(n_random)
    ]
    results = []
    for i, (kind, point, arg) in enumerate(cases):
        run = out / f"case{i:02d}"
        shutil.rmtree(run, ignore_errors=True)
        cmd = [sys.executable, "-m", "parafoil_rl.app.cli", "train", "--scenario", str(scenario), "--out", str(run)]
        env = dict(os.environ)
        if kind == "fault":
            env["PARAFOIL_FAULT_AT"] = f"{point}@{arg}"
            p = subprocess.run([*cmd, *TRAIN], env=env, capture_output=True, text=True, timeout=600)
            killed = p.returncode == -signal.SIGKILL
        else:
            proc = subprocess.Popen([*cmd, *TRAIN], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            time.sleep(arg)
            killed = proc.poll() is None
            proc.send_signal(signal.SIGKILL)
            proc.wait()
        log: list[str] = []
        try:
            finish(run, scenario, log)
            got = fingerprint(run)
            same = got == want
        except Exception as exc:  # noqa: BLE001 - a lost run is a result
            got, same = {"error": str(exc)[-300:]}, False
        results.append(
            {"case": i, "kind": kind, "point": point, "at": arg, "killed": killed, "identical": same, "log": log}
        )
        print(json.dumps(results[-1]), flush=True)
    summary = {
        "reference_wall_s": ref_s,
        "instants": len(results),
        "killed": sum(r["killed"] for r in results),
        "identical": sum(r["identical"] for r in results),
        "lost": sum(not r["identical"] for r in results),
        "seed": seed,
    }
    (out / "kill_results.json").write_text(json.dumps({"summary": summary, "cases": results}, indent=2))
    return summary


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    k = sub.add_parser("kill")
    k.add_argument("--random", type=int, default=24)
    k.add_argument("--seed", type=int, default=0)
    k.add_argument("--out", default="/tmp/parafoil-kill")
    args = p.parse_args()
    if args.what == "kill":
        print(json.dumps(kill_campaign(Path(args.out), args.random, args.seed)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
