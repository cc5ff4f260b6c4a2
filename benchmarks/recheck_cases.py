"""Fly every committed policy's recorded check case again and report what moved.

    .venv/bin/python benchmarks/recheck_cases.py            # report only
    .venv/bin/python benchmarks/recheck_cases.py --write    # re-record the ones beyond --tol

tests/policy/test_committed_policies.py flies each `results/policies/*/seed_*/policy.json`'s
check case and holds its landing error to 0.01 m. A change of the simulator that moves its
floating-point rounding (documented in docs/benchmarks.md) can move a closed-loop flight by more
than that, although every step agrees to float32 rounding. `--write` records the landing error
the current code flies for the same start (the start and the outcome are kept: a changed
outcome is reported and never re-recorded), in the manifest's own JSON layout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from parafoil_rl.experiments.reproduce import fly_check_case

ROOT = Path(__file__).resolve().parents[1] / "results" / "policies"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tol", type=float, default=0.01, help="metres; the test's tolerance (default 0.01)")
    ap.add_argument("--write", action="store_true", help="re-record the landing errors that moved beyond --tol")
    args = ap.parse_args(argv)
    moved = changed_outcome = 0
    for path in sorted(ROOT.glob("*/seed_*/policy.json")):
        text = path.read_text(encoding="utf-8")
        manifest = json.loads(text)
        case = manifest.get("check_case")
        if not case:
            continue
        flight = fly_check_case(path, case)
        err = float(flight.landing_error)
        if flight.outcome != case["outcome"]:
            changed_outcome += 1
            print(f"{path.parent.relative_to(ROOT)}: outcome {case['outcome']} -> {flight.outcome} (not re-recorded)")
            continue
        if abs(err - case["landing_error_m"]) <= args.tol:
            continue
        moved += 1
        print(f"{path.parent.relative_to(ROOT)}: {case['landing_error_m']:.4f} m -> {err:.4f} m")
        if args.write:
            indent = 1 if text.startswith('{\n "') else 2
            manifest["check_case"]["landing_error_m"] = err
            path.write_text(
                json.dumps(manifest, indent=indent) + ("\n" if text.endswith("\n") else ""), encoding="utf-8"
            )
    print(
        f"{moved} moved beyond {args.tol} m, {changed_outcome} changed outcome"
        + (" (re-recorded)" if args.write and moved else "")
    )
    return 1 if changed_outcome else 0


if __name__ == "__main__":
    sys.exit(main())
