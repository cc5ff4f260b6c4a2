"""Latency of one decision of an exported ONNX planner in onnxruntime, and its agreement with JAX.

    taskset -c 0 .venv/bin/python benchmarks/onnx_latency.py            # print
    taskset -c 0 .venv/bin/python benchmarks/onnx_latency.py --write    # also update docs/benchmarks.md

For each shipped planner named: export with `planners.export.to_onnx`, compare with the JAX
policy on 10,000 observations of the scenario (`export.sample_observations`, seed 0), then
time `InferenceSession.run` on one observation (batch 1, one intra-op thread) 2000 times
after 50 warm-up calls: median and 99th percentile. Needs the onnx extra.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import jax

from parafoil_rl.policy import onnx as export
from parafoil_rl.policy.store import load_planner
from parafoil_rl.sim import env

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import machine  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=["itd3-env1", "itd3-env2"])
    ap.add_argument("--samples", type=int, default=10_000)
    ap.add_argument("--write", action="store_true", help="rewrite the '## ONNX planner' section of docs/benchmarks.md")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.models:
            planner = load_planner(name)
            scenario = planner.manifest["scenario"]["name"]
            path = export.to_onnx(planner.params, Path(tmp) / f"{name}.onnx")
            obs = export.sample_observations(env.make_params(scenario), args.samples, seed=0)
            r = export.verify(path, planner.params, obs)
            r.update(model=name, scenario=scenario, size_kb=path.stat().st_size / 1024)
            rows.append(r)
            print(
                f"{name}: max |a_onnx - a_jax| = {r['max_abs_error']:.2e} over {r['n']}; "
                f"{r['latency_us_median']:.1f} us median, {r['latency_us_p99']:.1f} us p99; {r['size_kb']:.0f} KiB",
                flush=True,
            )
    model, cores, affinity = machine()
    print(f"machine: {model}, {cores} cores ({affinity} usable), onnxruntime {rows[0]['onnxruntime']}")
    if args.write:
        write_doc(rows, model, cores, args)


def write_doc(rows, model, cores, args):
    path = Path(__file__).resolve().parents[1] / "docs" / "benchmarks.md"
    table = "\n".join(
        f"| {r['model']} | {r['scenario']} | {r['n']:,} | {r['max_abs_error']:.1e} | {r['latency_us_median']:.1f} | "
        f"{r['latency_us_p99']:.1f} | {r['size_kb']:.0f} KiB |"
        for r in rows
    )
    load = os.getloadavg()[0]
    section = f"""## ONNX planner

Measured {time.strftime("%Y-%m-%d")} by `taskset -c 0 .venv/bin/python benchmarks/onnx_latency.py --write`: each shipped
planner exported by `parafoil-rl export` (jax2onnx), compared with the JAX policy on
{args.samples:,} observations of its scenario (states drawn over the area and altitudes, seed 0),
and one decision timed in onnxruntime {rows[0]["onnxruntime"]} (batch 1, one thread, 2000 calls
after warm-up). The observation itself (34 values, docs/model.md) is computed outside the
graph and not timed. Machine: {model}, {cores} cores, pinned to one; jax {jax.__version__},
Python {platform.python_version()}; load average {load:.1f} while measuring.

| planner | scenario | observations | max abs(a_onnx - a_jax) | median µs / decision | p99 µs | file |
|---|---|---:|---:|---:|---:|---:|
{table}
"""
    text = path.read_text(encoding="utf-8")
    if "## ONNX planner" in text:
        start = text.index("## ONNX planner")
        nxt = text.find("\n## ", start + 1)
        text = text[:start] + section + ("\n" + text[nxt + 1 :] if nxt >= 0 else "")
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
