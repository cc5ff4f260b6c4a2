"""How long a user waits for a command: wall time of each command cold (empty caches) and warm
(the second and third run), and where the seconds of one `plan` go.

    taskset -c 0 .venv/bin/python benchmarks/command_latency.py            # print
    taskset -c 0 .venv/bin/python benchmarks/command_latency.py --write    # also results/bench/command_latency.json
    .venv/bin/python benchmarks/command_latency.py --baseline 29119c2 --write   # side by side with a commit

Each command runs as a user runs it (a fresh `parafoil-rl` process) with XDG_CACHE_HOME pointed at
a fresh folder, so "cold" means no compiled or traced program on disk; "warm" reruns it with that
folder kept. Run it with nothing else on the machine; the JSON records the load average.

`--baseline REF` also runs every command from a checkout of the commit REF (a temporary git
worktree, on the same Python and packages), each run of it right after the same run of this
checkout, so that the two columns meet the same machine: the ratio is the number to quote.
CPU seconds (user + system, of the command's process and its children) are recorded beside
the wall times.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "plan": ["plan", "--scenario", "env1", "--start", "150", "150", "--heading", "45", "--out", "{tmp}/plan"],
    "evaluate --tests 100": ["evaluate", "--tests", "100"],
    "export": ["export", "--model", "itd3-env1", "--out", "{tmp}/planner.onnx"],
    "scenarios show": ["scenarios", "show", "env1", "--out", "{tmp}/env1.png"],
    "evaluate env2 --tests 1000 --shield": [
        "evaluate", "--model", "itd3-env2", "--scenario", "env2", "--tests", "1000", "--shield", "--out", "{tmp}/ev2",
    ],
    "demo": ["demo", "--quiet", "--out", "{tmp}/report"],  # make demo's job: two workers, every shipped planner
}  # fmt: skip


def timed(argv: list[str], env: dict) -> tuple[float, float]:
    """(wall s, CPU s) of one command in a fresh process (`python -m parafoil_rl.app.cli`)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "parafoil_rl.app.cli", *argv]
    subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    w = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return w, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def command_times(sources: dict[str, str | None], runs: int = 3) -> dict[str, dict[str, list]]:
    """For each command and each source (a src folder put first on PYTHONPATH; None: this
    checkout), `runs` runs in one cache folder per source: {command: {source: [[wall, cpu], ...]}}."""
    out = {}
    for name, argv in COMMANDS.items():
        with contextlib.ExitStack() as stack:
            tmps = {k: stack.enter_context(tempfile.TemporaryDirectory()) for k in sources}
            out[name] = {k: [] for k in sources}
            for _ in range(runs):
                for k, src in sources.items():  # interleaved: each run of one source beside the other's
                    env = {**os.environ, "XDG_CACHE_HOME": tmps[k]}
                    if src:
                        env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
                    out[name][k].append(timed([a.format(tmp=tmps[k]) for a in argv], env))
            for k, r in out[name].items():
                runs_text = ", ".join(f"{w:.2f} s ({c:.2f} CPU)" for w, c in r[1:])
                print(f"{name:<38} {k:<10} cold {r[0][0]:6.2f} s ({r[0][1]:.2f} CPU), then {runs_text}", flush=True)
    return out


@contextlib.contextmanager
def checkout(ref: str):
    """The `src` folder of commit `ref` in a temporary git worktree (removed afterwards)."""
    folder = tempfile.mkdtemp(prefix="baseline-")
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", folder, ref], check=True, capture_output=True
    )
    try:
        yield str(Path(folder) / "src")
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", folder], check=False)


PHASES = r"""
import time, json
t = [time.perf_counter()]
from parafoil_rl.experiments.compile_cache import enable_compile_cache
from parafoil_rl.experiments import flights
from parafoil_rl.sim.scenario import load_scenario
enable_compile_cache(); t.append(time.perf_counter())
sc = load_scenario("env1"); pl = flights.load_for("itd3-env1", sc); t.append(time.perf_counter())
start = (150.0, 150.0, 0.7853981633974483)
flight, timing = flights.plan_policy(pl, sc, start, True, None, 0); t.append(time.perf_counter())
flights.write_outputs("{out}", flight, flights.result_dict(flight, sc, "itd3-env1", "policy", 45.0, timing, pl.source), sc, "t")
t.append(time.perf_counter())
names = ["imports", "scenario + planner", "trace + compile + two flights", "outputs (CSV, JSON, figure)"]
print(json.dumps(dict(zip(names, [b - a for a, b in zip(t, t[1:])]))))
"""


def plan_phases() -> list[dict[str, float]]:
    """Seconds per phase of one plan, cold then warm (same cache folder)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "XDG_CACHE_HOME": tmp}
        code = PHASES.replace("{out}", f"{tmp}/plan")
        runs = []
        for _ in range(3):
            p = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True)
            runs.append(json.loads(p.stdout.strip().splitlines()[-1]))
        for label, r in zip(("cold", "warm", "warm"), runs):
            print(f"plan phases ({label}): " + ", ".join(f"{k} {v:.2f} s" for k, v in r.items()))
        return runs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="also write results/bench/command_latency.json")
    ap.add_argument("--baseline", metavar="REF", help="also run every command from commit REF, side by side")
    ap.add_argument(
        "--baseline-packages",
        metavar="DIR",
        help="a folder of packages put on the baseline's PYTHONPATH after its src, e.g. "
        "`pip install --target DIR ml_dtypes==0.7.0` for the packages REF was installed with",
    )
    args = ap.parse_args()
    with contextlib.ExitStack() as stack:
        sources: dict[str, str | None] = {"this": None}
        if args.baseline:
            src = stack.enter_context(checkout(args.baseline))
            sources[args.baseline] = src + (os.pathsep + args.baseline_packages if args.baseline_packages else "")
        load_before = os.getloadavg()
        times = command_times(sources)
    result = {
        "load_average_before": load_before,
        "commands": {
            name: {k: [{"wall_s": w, "cpu_s": c} for w, c in r] for k, r in t.items()} for name, t in times.items()
        },
        "baseline": args.baseline,
        "baseline_packages": sorted(p.name for p in Path(args.baseline_packages).glob("*.dist-info"))
        if args.baseline_packages
        else None,
        "plan_phases_s": plan_phases(),
        "load_average_after": os.getloadavg(),
    }
    if args.write:
        path = ROOT / "results" / "bench" / "command_latency.json"
        path.write_text(json.dumps(result, indent=1) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
