"""How long a user waits for a command: wall time of each command cold (empty caches) and warm
(the second and third run), and where the seconds of one `plan` go.

    taskset -c 0 .venv/bin/python benchmarks/command_latency.py            # print
    taskset -c 0 .venv/bin/python benchmarks/command_latency.py --write    # also results/bench/command_latency.json

Each command runs as a user runs it (a fresh `parafoil-rl` process) with XDG_CACHE_HOME pointed at
a fresh folder, so "cold" means no compiled or traced program on disk; "warm" reruns it with that
folder kept. Run it with nothing else on the machine; the JSON records the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CLI = str(Path(sys.executable).with_name("parafoil-rl"))
COMMANDS = {
    "plan": ["plan", "--scenario", "env1", "--start", "150", "150", "--heading", "45", "--out", "{tmp}/plan"],
    "evaluate --tests 100": ["evaluate", "--tests", "100"],
    "export": ["export", "--model", "itd3-env1", "--out", "{tmp}/planner.onnx"],
    "scenarios show": ["scenarios", "show", "env1", "--out", "{tmp}/env1.png"],
}


def wall(argv: list[str], env: dict) -> float:
    t0 = time.perf_counter()
    subprocess.run([CLI, *argv], env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - t0


def command_times(runs: int = 3) -> dict[str, list[float]]:
    out = {}
    for name, argv in COMMANDS.items():
        with tempfile.TemporaryDirectory() as tmp:
            env = {**os.environ, "XDG_CACHE_HOME": tmp}
            argv = [a.format(tmp=tmp) for a in argv]
            out[name] = [wall(argv, env) for _ in range(runs)]
            print(f"{name:<22} cold {out[name][0]:6.2f} s, then " + ", ".join(f"{t:.2f} s" for t in out[name][1:]))
    return out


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
    args = ap.parse_args()
    result = {
        "load_average_before": os.getloadavg(),
        "commands_wall_s": command_times(),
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
