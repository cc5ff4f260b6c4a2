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

OPEN = (Path(__file__).resolve().parents[1] / "tests" / "data" / "open.toml").read_text()  # shared with the tests
TRAIN = [
    "--algo", "td3", "--episodes", "48", "--seed", "3", "--set", "warmup_steps=200", "--set", "buffer_size=4000",
    "--set", "batch_size=32", "--set", "hidden=[16,16]", "--checkpoint-every", "4", "--chunk-steps", "64",
    "--eval-every", "0", "--quiet",
]  # fmt: skip
POINTS = [
    f"{when}-rename:{name}"
    for name in ("state.npz", "state.json", "policy.npz", "policy.json", "config.json", "train_summary.json")
    for when in ("before", "after")
]
WALL_COLUMNS = ("wall_s", "chunk_steps_per_s", "steps_per_s")  # steps_per_s: logs of older runs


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
    from parafoil_rl.files import open_text  # the log may be gzipped (episodes.csv.gz)

    with open_text(run / "episodes.csv") as f:
        rows = list(csv.DictReader(f))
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
            r = cli(["train", "--resume", str(run), "--quiet"])
            log.append(f"resume rc={r.returncode}")
        else:
            r = cli(["train", "--scenario", str(scenario), "--out", str(run), *TRAIN])
            log.append(f"restart rc={r.returncode}")
        if r.returncode not in (0,):
            log.append(r.stderr.strip().splitlines()[-1] if r.stderr.strip() else "")
    raise RuntimeError(f"{run}: not finished after 5 tries: {log}")


def kill_campaign(out: Path, n_random: int, seed: int, n_training: int = 0, faults: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    scenario = out / "open.toml"
    scenario.write_text(OPEN)
    ref = out / "reference"
    shutil.rmtree(ref, ignore_errors=True)
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-m", "parafoil_rl.app.cli", "train", "--scenario", str(scenario), "--out", str(ref), *TRAIN],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    while not (ref / "checkpoint" / "state.json").exists() and proc.poll() is None:
        time.sleep(0.01)
    t_first = time.perf_counter() - t0
    if proc.wait() != 0:
        raise RuntimeError(proc.stderr.read())
    ref_s = time.perf_counter() - t0
    want = fingerprint(ref)
    rng = random.Random(seed)
    once = ("config.json", "train_summary.json")  # written once per process
    cases = [("fault", p, 1 if p.endswith(once) else 1 + rng.randrange(12)) for p in POINTS] if faults else []
    # random instants: uniform over the whole process life, or (training) after its first checkpoint
    cases += [("random", None, rng.uniform(0.5, ref_s)) for _ in range(n_random)]
    cases += [("training", None, rng.uniform(0.0, ref_s - t_first)) for _ in range(n_training)]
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
            while kind == "training" and not (run / "checkpoint" / "state.json").exists() and proc.poll() is None:
                time.sleep(0.01)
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
        "reference_first_checkpoint_s": t_first,
        "by_kind": {k: sum(r["kind"] == k for r in results) for k in ("fault", "random", "training")},
        "resumed": sum(any(x.startswith("resume") for x in r["log"]) for r in results),
        "restarted": sum(any(x.startswith("restart") for x in r["log"]) for r in results),
        "instants": len(results),
        "killed": sum(r["killed"] for r in results),
        "identical": sum(r["identical"] for r in results),
        "lost": sum(not r["identical"] for r in results),
        "seed": seed,
    }
    (out / "kill_results.json").write_text(json.dumps({"summary": summary, "cases": results}, indent=2))
    return summary


def _zones(n: int) -> str:
    return "".join(
        f"[[no_fly_zones]]\nx = {10 + i % 380}.0\ny = {10 + (i // 380) % 380}.0\nradius = 1.0\n" for i in range(n)
    )


def input_cases(d: Path) -> list[tuple[str, list[str]]]:
    """(label, argv) of malformed or extreme inputs; every one must be refused in one line."""
    sc = {
        "altitude-1e12": OPEN.replace("altitude = 120.0", "altitude = 1e12"),
        "dt-1e-9": OPEN.replace("[target]", "[vehicle]\ndt = 1e-9\n[target]"),
        "area-1e308": OPEN.replace("x_min = 0.0", "x_min = -1e308").replace("x_max = 400.0", "x_max = 1e308"),
        "value-10^400": OPEN.replace("x_max = 400.0", "x_max = 1" + "0" * 400),
        "zones-200000": OPEN + _zones(200_000),
        "zones-201": OPEN + _zones(201),
        "no-free-area": OPEN.replace("x = 200.0\ny = 200.0", "x = 1.0\ny = 1.0")
        + "[[no_fly_zones]]\nx = 220.0\ny = 220.0\nradius = 309.0\n",
        "target-in-zone": OPEN + "[[no_fly_zones]]\nx = 200.0\ny = 200.0\nradius = 10.0\n",
        "wind-too-strong": OPEN + "[wind]\nx = 9.0\n",
        "nan-altitude": OPEN.replace("altitude = 120.0", "altitude = nan"),
        "string-altitude": OPEN.replace("altitude = 120.0", 'altitude = "high"'),
        "unknown-key": OPEN + "[vehicle]\nwings = 2\n",
        "not-toml": "this is [ not toml",
        "empty": "",
        "flight-steps": OPEN.replace("altitude = 120.0", "altitude = 9000.0") + "[vehicle]\ndt = 0.01\n",
        "negative-radius": OPEN + "[[no_fly_zones]]\nx = 50.0\ny = 50.0\nradius = -5.0\n",
        "reward-K-1e30": OPEN + "[reward]\nK = 1e30\n",
        "zero-area": OPEN.replace("x_max = 400.0", "x_max = 0.0"),
    }
    paths = {}
    for name, text in sc.items():
        paths[name] = d / f"{name}.toml"
        paths[name].write_text(text)
    (d / "binary.toml").write_bytes(b"\x00\xff\xfe\x80 binary")
    (d / "bad-config.toml").write_text("episodes = [1, 2")
    (d / "dir").mkdir(exist_ok=True)
    bad_run = d / "bad-run"
    bad_run.mkdir(exist_ok=True)
    (bad_run / "config.json").write_text("{not json")
    cases: list[tuple[str, list[str]]] = []
    for name, path in paths.items():
        cases.append((f"evaluate scenario {name}", ["evaluate", "--scenario", str(path), "--tests", "5"]))
    for name in ("altitude-1e12", "zones-200000", "no-free-area", "value-10^400"):
        cases.append((f"plan scenario {name}", ["plan", "--scenario", str(paths[name]), "--start", "5", "5"]))
        cases.append((f"simulate scenario {name}", ["simulate", "--scenario", str(paths[name])]))
        cases.append((f"train scenario {name}", ["train", "--scenario", str(paths[name]), "--out", str(d / "t")]))
    out = ["--out", str(d / "never")]
    cases += [
        ("train --seed 1e20", ["train", "--seed", "99999999999999999999", *out]),
        ("train --seed -1", ["train", "--seed", "-1", *out]),
        ("train --seeds 1 2^32", ["train", "--seeds", "1", "4294967296", *out]),
        ("train --episodes 0", ["train", "--episodes", "0", *out]),
        ("train --episodes -5", ["train", "--episodes", "-5", *out]),
        ("train --episodes 3 (budget)", ["train", "--episodes", "3", *out]),
        ("train --checkpoint-every 0", ["train", "--checkpoint-every", "0", *out]),
        ("train --workers 0", ["train", "--seeds", "1", "2", "--workers", "0", *out]),
        ("train --eval-every -1", ["train", "--eval-every", "-1", *out]),
        ("train --chunk-steps 0", ["train", "--chunk-steps", "0", *out]),
        ("train --set actor_lr=inf", ["train", "--set", "actor_lr=inf", *out]),
        ("train --set critic_lr=nan", ["train", "--set", "critic_lr=nan", *out]),
        ("train --set gamma=1e400", ["train", "--set", "gamma=1e400", *out]),
        ("train --set unknown key", ["train", "--set", "wings=2", *out]),
        ("train --set hidden=[0]", ["train", "--set", "hidden=[0]", *out]),
        ("train --set episodes=1e10", ["train", "--set", "episodes=1e10", *out]),
        ("train --set seed=-3", ["train", "--set", "seed=-3", *out]),
        ("train --set no equals", ["train", "--set", "gamma", *out]),
        ("train --config binary", ["train", "--config", str(d / "binary.toml"), *out]),
        ("train --config missing", ["train", "--config", str(d / "missing.toml"), *out]),
        ("train --config bad TOML", ["train", "--config", str(d / "bad-config.toml"), *out]),
        ("train --scenario missing", ["train", "--scenario", str(d / "missing.toml"), *out]),
        ("train --resume missing", ["train", "--resume", str(d / "nothing")]),
        ("train --resume bad config.json", ["train", "--resume", str(bad_run)]),
        ("evaluate --tests 0", ["evaluate", "--tests", "0"]),
        ("evaluate --tests 10^7", ["evaluate", "--tests", "10000000"]),
        ("evaluate --seed -1", ["evaluate", "--seed", "-1"]),
        ("evaluate --json DIR", ["evaluate", "--tests", "5", "--json", str(d / "dir")]),
        ("evaluate --json under a file", ["evaluate", "--tests", "5", "--json", str(d / "binary.toml" / "x.json")]),
        ("evaluate --model missing", ["evaluate", "--model", str(d / "nothing"), "--tests", "5"]),
        ("evaluate --model a run folder without policy", ["evaluate", "--model", str(bad_run), "--tests", "5"]),
        ("plan --start outside", ["plan", "--start", "-50", "5", "--out", str(d / "p")]),
        ("plan --start nan", ["plan", "--start", "nan", "5", "--out", str(d / "p")]),
        ("plan --heading inf", ["plan", "--start", "100", "100", "--heading", "inf", "--out", str(d / "p")]),
        ("plan --model missing", ["plan", "--start", "100", "100", "--model", str(d / "x"), "--out", str(d / "p")]),
        ("simulate --starts 0", ["simulate", "--starts", "0", "--out", str(d / "s")]),
        ("simulate --starts 10^6", ["simulate", "--starts", "1000000", "--out", str(d / "s")]),
        ("simulate --seed 2^32", ["simulate", "--seed", "4294967296", "--out", str(d / "s")]),
        ("reproduce --episodes 0", ["reproduce", "--quick", "--episodes", "0", "--out", str(d / "r")]),
        ("reproduce --episodes -1", ["reproduce", "--quick", "--episodes", "-1", "--out", str(d / "r")]),
        ("reproduce --tests 0", ["reproduce", "--quick", "--tests", "0", "--out", str(d / "r")]),
        ("reproduce --workers 0", ["reproduce", "--quick", "--workers", "0", "--out", str(d / "r")]),
        ("reproduce --only unknown", ["reproduce", "--quick", "--only", "nope", "--out", str(d / "r")]),
        ("reproduce --set x=inf", ["reproduce", "--quick", "--set", "actor_lr=inf", "--out", str(d / "r")]),
        ("demo --tests 0", ["demo", "--tests", "0", "--out", str(d / "demo")]),
        ("demo --seed -1", ["demo", "--seed", "-1", "--out", str(d / "demo")]),
    ]
    return cases


def manifest_cases(d: Path) -> list[tuple[str, list[str]]]:
    """Policy folders whose manifest or arrays are broken, flown through evaluate."""
    import jax

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from parafoil_rl.learn import agents
    from parafoil_rl.learn import training_run as trainer
    from parafoil_rl.policy import checkpoint as ckpt
    from parafoil_rl.policy import networks as nets
    from parafoil_rl.sim import env
    from parafoil_rl.sim.scenario import load_scenario

    cfg = agents.load_config("itd3", {"hidden": [16, 16]})
    actor = nets.init_actor(jax.random.PRNGKey(0), env.OBS_SIZE, cfg.hidden)
    edits = {
        "hidden-null": lambda m: m.update(hidden=None),
        "hidden-strings": lambda m: m.update(hidden=["a"]),
        "scenario-string": lambda m: m.update(scenario="env1"),
        "scenario-no-area": lambda m: m["scenario"].pop("area"),
        "obs-size": lambda m: m.update(obs_size=3),
        "kind-state": lambda m: m.update(kind="train_state"),
        "list-manifest": None,
        "torn-npz": None,
    }
    cases = []
    for name, edit in edits.items():
        stem = d / f"m-{name}" / "policy"
        ckpt.save(stem, actor, trainer.policy_manifest(cfg, load_scenario("env1"), 0))
        m = json.loads(stem.with_suffix(".json").read_text())
        if name == "list-manifest":
            stem.with_suffix(".json").write_text("[1, 2, 3]")
            data = stem.with_suffix(".npz").read_bytes()
            stem.with_suffix(".npz").write_bytes(data[: len(data) // 2])
        elif name == "torn-npz":
            data = stem.with_suffix(".npz").read_bytes()
            stem.with_suffix(".npz").write_bytes(data[: len(data) - 100])
        else:
            edit(m)
            stem.with_suffix(".json").write_text(json.dumps(m))
        cases.append((f"evaluate manifest {name}", ["evaluate", "--model", str(stem), "--tests", "5"]))
    return cases


def inputs_campaign(out: Path, timeout: float = 30.0) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    cases = input_cases(out) + manifest_cases(out)
    results = []
    for label, argv in cases:
        t0 = time.perf_counter()
        try:
            r = cli(argv, timeout=timeout)
            rc, err, hang = r.returncode, r.stderr, False
        except subprocess.TimeoutExpired:
            rc, err, hang = None, "", True
        wall = time.perf_counter() - t0
        lines = [x for x in err.strip().splitlines() if x]
        traceback = "Traceback" in err
        errors = [x for x in lines if ": error: " in x]
        one_line = len(errors) == 1 and all(x.startswith("parafoil-rl ") for x in lines)
        results.append(
            {
                "case": label,
                "rc": rc,
                "wall_s": round(wall, 2),
                "hang": hang,
                "traceback": traceback,
                "silent_success": rc == 0,
                "one_line": one_line,
                "message": errors[0] if errors else (lines[-1] if lines else ""),
            }
        )
        print(json.dumps(results[-1]), flush=True)
    summary = {
        "cases": len(results),
        "tracebacks": sum(r["traceback"] for r in results),
        "hangs": sum(r["hang"] for r in results),
        "silent_successes": sum(r["silent_success"] for r in results),
        "not_one_line": sum(not r["one_line"] for r in results),
        "max_wall_s": max(r["wall_s"] for r in results),
        "timeout_s": timeout,
    }
    (out / "input_results.json").write_text(json.dumps({"summary": summary, "cases": results}, indent=2))
    return summary


def sizes(out: Path, steps: int) -> dict:
    """Checkpoint sizes on env1 with the shipped ITD3 config (500,000-transition buffer), after
    `steps` env steps: the old layout (whole buffer, uncompressed), the new mid-run checkpoint
    (filled part, compressed), and the finished run's (buffer dropped)."""
    import jax

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from parafoil_rl.learn import agents
    from parafoil_rl.learn import training_run as trainer
    from parafoil_rl.policy import checkpoint as ckpt
    from parafoil_rl.sim import env
    from parafoil_rl.sim.scenario import load_scenario

    out.mkdir(parents=True, exist_ok=True)
    cfg = agents.load_config("itd3", {"seed": 0})
    scenario = load_scenario("env1")
    init, run = trainer.make_parafoil_train(cfg, env.make_params(scenario))
    state = init(jax.random.PRNGKey(0))
    while int(state.steps) < steps:
        state, _ = run(state)
    ckpt.save(out / "old" / "state", state, {"kind": "train_state"})
    trainer.save_checkpoints(out / "mid", state, cfg, scenario, int(state.episodes), 0.0, keep_buffer=True)
    trainer.save_checkpoints(out / "end", state, cfg, scenario, int(state.episodes), 0.0, keep_buffer=False)
    return {
        "steps": int(state.steps),
        "episodes": int(state.episodes),
        "buffer_filled": int(state.buffer.size),
        "buffer_capacity": cfg.buffer_size,
        "old_state_npz_bytes": (out / "old" / "state.npz").stat().st_size,
        "mid_run_state_npz_bytes": (out / "mid" / "checkpoint" / "state.npz").stat().st_size,
        "finished_state_npz_bytes": (out / "end" / "checkpoint" / "state.npz").stat().st_size,
        "policy_npz_bytes": (out / "end" / "policy.npz").stat().st_size,
    }


def nan_campaign(tests: int, seed: int) -> dict:
    """NaN / inf injected into weights, actions and states: flights reported as landed must be 0."""
    import jax
    import jax.numpy as jnp

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
    from parafoil_rl.evaluation import metrics, rollout
    from parafoil_rl.planners import ocp
    from parafoil_rl.policy.store import load_planner
    from parafoil_rl.sim import env
    from parafoil_rl.sim.gym_env import ParafoilEnv
    from parafoil_rl.sim.scenario import load_scenario

    scenario = load_scenario("env1")
    params = env.make_params(scenario)
    planner = load_planner("itd3-env1", scenario)
    starts = np.asarray(rollout.random_starts(jax.random.PRNGKey(seed), tests, params))
    rows = []

    def record(label, outcome, poisoned):
        outcome, poisoned = np.asarray(outcome), np.asarray(poisoned, bool)
        m = metrics.summarize(outcome, np.full(outcome.shape, np.nan))
        rows.append(
            {
                "case": label,
                "flights": int(outcome.size),
                "poisoned": int(poisoned.sum()),
                "poisoned_landed": int(np.sum(poisoned & (outcome == env.LANDED))),
                "poisoned_invalid": int(np.sum(poisoned & (outcome == env.INVALID))),
                "crash_rate": m["crash_rate"],
            }
        )
        print(json.dumps(rows[-1]), flush=True)

    clean = rollout.fly(planner.apply, planner.params, params, starts)
    record("clean weights (reference)", clean.outcome, np.zeros(tests, bool))
    leaves, treedef = jax.tree_util.tree_flatten(planner.params)
    for label, value, where in (
        ("NaN in every weight", np.nan, "all"),
        ("one NaN weight (first layer)", np.nan, "one"),
        ("one +inf weight (first layer)", np.inf, "one"),
        ("one NaN bias (last layer)", np.nan, "last"),
    ):
        new = [np.array(x) for x in leaves]
        if where == "all":
            new = [np.full_like(x, value) for x in new]
        elif where == "one":
            new[0].flat[3] = value
        else:
            new[-1].flat[0] = value
        poisoned = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(x) for x in new])
        r = rollout.fly(planner.apply, poisoned, params, starts)
        record(f"weights: {label}", r.outcome, np.ones(tests, bool))

    def nan_late(p, obs):  # a NaN action once the glide distance falls below 150 m
        a = planner.apply(p, obs)
        return jnp.where(obs[9] * env.OBS_SCALE < 150.0, jnp.nan, a)

    r = rollout.fly(nan_late, planner.params, params, starts)
    got_nan = np.any(np.isnan(np.asarray(r.actions)) & np.asarray(r.alive), axis=0)
    record("actions: NaN late in the flight", r.outcome, got_nan)
    for label, col in (("x", 0), ("heading", 2)):
        bad = starts.copy()
        bad[::2, col] = np.nan  # every other start
        r = rollout.fly(planner.apply, planner.params, params, bad)
        record(f"states: NaN start {label} (every other flight)", r.outcome, np.isnan(bad[:, col]))
    states = rollout.starts_to_states(starts, params)
    states = states._replace(z=jnp.where(jnp.arange(tests) % 2 == 0, jnp.nan, states.z))
    r = rollout.rollout(planner.apply, planner.params, params, states, env.max_steps(params))
    record("states: NaN altitude (every other flight)", r.outcome, np.arange(tests) % 2 == 0)
    # the OCP's simulator check: a plan with a NaN control
    outcomes = []
    for s0 in starts[:20]:
        acts = np.zeros(env.max_steps(params), np.float32)
        acts[10] = np.nan
        outcomes.append(env.OUTCOMES.index(ocp.fly_actions(params, tuple(s0), acts)["outcome"]))
    record("OCP check: NaN control at step 10", np.array(outcomes), np.ones(len(outcomes), bool))
    # the Gymnasium face refuses a NaN action outright
    genv = ParafoilEnv(scenario="env1")
    genv.reset(seed=0)
    try:
        genv.step(np.array([np.nan], np.float32))
        refused = False
    except ValueError:
        refused = True
    summary = {
        "tests": tests,
        "seed": seed,
        "poisoned_flights": sum(r["poisoned"] for r in rows),
        "poisoned_landed": sum(r["poisoned_landed"] for r in rows),
        "gymnasium_nan_action_refused": refused,
    }
    return {"summary": summary, "cases": rows}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="what", required=True)
    k = sub.add_parser("kill")
    k.add_argument("--random", type=int, default=24)
    k.add_argument("--seed", type=int, default=0)
    k.add_argument("--training", type=int, default=0, help="random kills after the first checkpoint")
    k.add_argument("--no-faults", action="store_true")
    k.add_argument("--out", default="/tmp/parafoil-kill")
    i = sub.add_parser("inputs")
    i.add_argument("--out", default="/tmp/parafoil-inputs")
    i.add_argument("--timeout", type=float, default=30.0)
    z = sub.add_parser("sizes")
    z.add_argument("--out", default="/tmp/parafoil-sizes")
    z.add_argument("--steps", type=int, default=20_000)
    n = sub.add_parser("nan")
    n.add_argument("--tests", type=int, default=1000)
    n.add_argument("--seed", type=int, default=123)
    args = p.parse_args()
    if args.what == "nan":
        print(json.dumps(nan_campaign(args.tests, args.seed)["summary"]))
    if args.what == "sizes":
        print(json.dumps(sizes(Path(args.out), args.steps)))
    if args.what == "inputs":
        print(json.dumps(inputs_campaign(Path(args.out), args.timeout)))
    if args.what == "kill":
        print(json.dumps(kill_campaign(Path(args.out), args.random, args.seed, args.training, not args.no_faults)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
