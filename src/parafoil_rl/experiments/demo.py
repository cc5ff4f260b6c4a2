"""The main job on the shipped defaults as a library call (`run_demo`): the shipped planners on the
paper's cases and on random tests, the tables and a report folder. The `demo` command
(app/demo.py) parses its flags and calls it; its help describes the report."""

from __future__ import annotations

import datetime as _dt
import math
import multiprocessing
import os
import resource
import shutil
import time
import warnings
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

from parafoil_rl import __version__, files
from parafoil_rl.evaluation import plant_rollout, rollout
from parafoil_rl.experiments import paper_cases, plots, report
from parafoil_rl.policy import store as trained
from parafoil_rl.sim import env
from parafoil_rl.sim.disturbance import load_disturbance
from parafoil_rl.sim.scenario import Scenario, load_scenario

SCENARIOS = ("env1", "env2")
ALGO_ORDER = ("itd3", "td3", "ddpg")
CASE_BATCH = 8  # case starts are flown in batches of this size, so every scenario shares one compile


def process_age() -> float | None:
    """Seconds since this process started (Linux /proc; None elsewhere): the wall time a user
    sees, Python and JAX start-up included."""
    try:
        start_ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        uptime = float(Path("/proc/uptime").read_text().split()[0])
        return uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return None


class Progress:
    def __init__(self, quiet: bool = False):
        self.t0 = time.perf_counter()
        self.quiet = quiet

    def __call__(self, msg: str) -> None:
        if not self.quiet:
            print(f"[{time.perf_counter() - self.t0:5.1f} s] {msg}", flush=True)

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.t0


# ---------------------------------------------------------------------------------------------
# Planners


def discover(planners_dir: str | Path | None = None) -> dict[str, Path]:
    """name -> policy stem: the shipped planners, or those in `planners_dir` (NAME/policy.json)."""
    if planners_dir is None:
        return {n: trained.resolve(n) for n in trained.shipped_names()}
    root = Path(planners_dir)
    if not root.is_dir():
        raise ValueError(f"--zoo {root}: not a folder")
    return {p.name: p / "policy" for p in sorted(root.iterdir()) if (p / "policy.json").is_file()}


def _algo_of(name: str, manifest: dict) -> str:
    return str(manifest.get("algo") or name.split("-")[0])


def _sort_key(name: str) -> tuple:
    algo = name.split("-")[0]
    return (ALGO_ORDER.index(algo) if algo in ALGO_ORDER else len(ALGO_ORDER), name)


def planners_for(
    scenario: Scenario, available: dict[str, Path], robust: bool = False
) -> list[tuple[str, trained.TrainedPlanner]]:
    """The planners named ALGO-<scenario name>, default (ITD3) first, then the generalists
    (trained on a scenario distribution: they fly any scenario). The robust ones
    (ALGO-robust-<scenario>, trained under disturbances) only with `robust` (demo --disturbance)."""
    out = []
    for n in sorted(available, key=_sort_key):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            planner = trained.load_planner(available[n], scenario)  # loaded once: its manifest decides below
        specialist = n.endswith(f"-{scenario.name}") and (robust or "-robust-" not in n)
        if specialist:  # one trained on a scenario of this name but other content is not this one's specialist
            if not trained.scenario_mismatch(planner.manifest, scenario, n):
                out.append((n, planner))
        elif trained.generalist_ranges(planner.manifest):
            out.append((n, planner))
    return out


def check_required(available: dict[str, Path], scenarios: list[Scenario], where: str) -> None:
    missing = [name for name in map(trained.default_planner_name, scenarios) if name not in available]
    if missing:
        have = ", ".join(sorted(available)) or "none"
        raise ValueError(
            f"shipped planner(s) missing: {', '.join(missing)} (looked in {where}; found: {have}). "
            f"Train one with `parafoil-rl train --algo itd3 --scenario SCENARIO` and pass "
            f"--zoo, or reinstall the package"
        )


# ---------------------------------------------------------------------------------------------
# Evaluation: evaluate.py's procedure for one model, kept per planner so the per-test results
# also give the failure case: the same starts (evaluate.draw_test_starts) for every planner, the
# feasibility labels once per scenario, metrics.aggregate for the 95% bootstrap CIs.


def evaluate_planners(
    named: list[tuple[str, trained.TrainedPlanner]],
    scenario: Scenario,
    tests: int,
    seed: int,
    extra_starts=(),
    shield: bool = False,
    disturbance=None,
    plant: str = "4dof",
):
    """Fly every planner from the same `tests` random starts (then `extra_starts`, in the same batch,
    so one compile serves both) on `plant` ("4dof" or "6dof"), through the safety shield with
    `shield`, under `disturbance` (the same draws for every planner).

    Returns (starts, labels, per-planner numpy rollouts of all starts, per-planner metrics of the
    tests in metrics.aggregate form, the table as Markdown)."""
    from parafoil_rl.evaluation import metrics
    from parafoil_rl.evaluation.evaluate import draw_disturbance_keys, draw_test_starts
    from parafoil_rl.evaluation.feasibility import unavoidable

    params = env.make_params(scenario)
    starts = draw_test_starts(params, tests, seed)
    labels = unavoidable(starts, params)
    batch = np.concatenate([starts, np.asarray(extra_starts, np.float32).reshape(-1, 3)]).astype(np.float32)
    flown, rows = {}, []
    for name, pl in named:
        flown_params = env.with_disturbance(trained.flight_params(pl, scenario), disturbance)
        keys = draw_disturbance_keys(flown_params, len(batch), seed)
        r = rollout.to_numpy(plant_rollout.fly_on(plant, pl.apply, pl.params, flown_params, batch, shield, keys))
        flown[name] = r
        per_test = {"outcome": r.outcome[:tests], "landing_error": r.landing_error[:tests], "unavoidable": labels}
        agg = metrics.aggregate([per_test])
        rows.append((name, {k: v for k, v in agg.items() if isinstance(v, dict)}))
    return starts, labels, flown, rows, metrics.format_table(rows)


# ---------------------------------------------------------------------------------------------
# One scenario


def _fly_padded(
    planner, params, starts: list, label: str, shield: bool = False, seed: int = 0, plant: str = "4dof"
) -> list[paper_cases.Flight]:
    """Fly starts in batches of CASE_BATCH (padding with the first start) so the compile is shared."""
    out = []
    for i in range(0, len(starts), CASE_BATCH):
        chunk = list(starts[i : i + CASE_BATCH])
        n = len(chunk)
        chunk += [chunk[0]] * (CASE_BATCH - n)
        keys = None
        if params.disturbance is not None:
            keys = env.disturbance_keys(jax.random.fold_in(jax.random.PRNGKey(seed), i), CASE_BATCH)
        out += paper_cases.fly_starts(planner.apply, planner.params, params, chunk, label, shield, keys, plant)[:n]
    return out


def _guidance_baseline():
    """A planner-like object for parafoil_rl.planners.guidance's geometric law, when that module is installed."""
    try:
        from parafoil_rl.planners.guidance import guidance_policy
    except ImportError:
        return None
    return SimpleNamespace(apply=guidance_policy, params=np.zeros((), np.float32))  # params are ignored


def run_scenario(
    scenario: Scenario,
    named: list[tuple[str, trained.TrainedPlanner]],
    folder: Path,
    tests: int,
    seed: int,
    log: Progress,
    ocp: bool = False,
    shield: bool = True,
    disturbance=None,
    plant: str = "4dof",
) -> dict[str, Any]:
    """One scenario's section of the report, on `plant`: its tables, case flights and figures (in `folder`)."""
    params = env.with_disturbance(env.make_params(scenario), disturbance)
    default_name, default = named[0]
    cases = paper_cases.paper_cases(scenario) or paper_cases.drawn_cases(scenario, seed=seed)
    starts = [c.start for c in cases]

    log(
        f"{scenario.name}: flying {len(cases)} case starts and {tests} random tests (seed {seed}) with "
        f"{', '.join(n for n, _ in named)}"
        + (" through the safety shield" if shield else "")
        + (" on the 6-DOF plant" if plant == "6dof" else "")
    )
    padded = starts + [starts[0]] * (-len(starts) % CASE_BATCH)  # same batch shape for every scenario
    tstarts, labels, flown, rows, table = evaluate_planners(
        named, scenario, tests, seed, padded, shield, disturbance, plant
    )
    flights = {
        name: paper_cases.flights_from_rollout(_take(flown[name], slice(tests, tests + len(starts))), name)
        for name, _ in named
    }
    flights.update(_baseline_case_flights(scenario, params, cases, log, ocp, shield, disturbance, seed, plant))
    how = _evaluation_method(labels, shield, params, disturbance, plant)

    # Failure case among the same tests, for the default planner.
    r = flown[default_name]
    fail = paper_cases.find_failure(r.outcome[:tests], r.landing_error[:tests], tstarts, labels)

    log(f"{scenario.name}: drawing figures")
    figures = _case_figures(scenario, cases, flights, default_name, folder)
    failure, failure_figures = _failure_figure(scenario, r, fail, labels, tests, default_name, folder)
    figures += failure_figures + _start_and_reward_figures(scenario, tstarts, named, tests, folder)
    case_rows = _case_rows(cases, flights)
    replay_html = _replay_html(scenario, cases, flights[default_name], default_name)

    return {
        "name": scenario.name,
        "description": getattr(scenario, "description", "") or "",
        "wind": list(scenario.wind),
        "tests": tests,
        "seed": seed,
        "table": table,
        "evaluation": [{"label": n, **m} for n, m in rows],
        "evaluation_method": how,
        "paper": report.PAPER.get(scenario.name),
        "cases": case_rows,
        "failure": failure,
        "figures": figures,
        "replay_html": replay_html,
        "shield": bool(shield),
        "disturbance": None if params.disturbance is None else disturbance.name,
        "plant": plant,
    }


def _baseline_case_flights(scenario, params, cases, log, ocp, shield, disturbance, seed, plant) -> dict[str, list]:
    """The guidance law's case flights (when installed) and, with `ocp`, the OCP's."""
    starts = [c.start for c in cases]
    flights: dict[str, list] = {}
    g = _guidance_baseline()
    if g is not None:
        try:
            flights["guidance"] = _fly_padded(g, params, starts, "guidance", shield, seed, plant)
        except Exception as exc:  # another engineer's module: never let it sink the demo
            log(f"{scenario.name}: guidance baseline skipped ({type(exc).__name__}: {exc})")
    if ocp:
        from parafoil_rl.experiments.flights import plan_mpc, plan_ocp

        ocp_flights = []
        for c in cases:
            try:
                if params.disturbance is None and plant == "4dof":
                    ocp_flights.append(plan_ocp(scenario, c.start)[0])
                else:  # the one plan, flown open loop in the disturbance or on the plant
                    ocp_flights.append(plan_mpc(scenario, c.start, disturbance, seed, None, plant)[0])
            except ValueError as exc:
                log(f"{scenario.name}: OCP failed on {c.label}: {exc}")
                ocp_flights.append(None)
        if any(f is not None for f in ocp_flights):
            flights["ocp"] = ocp_flights

    return flights


def _case_rows(cases, flights: dict[str, list]) -> list[dict]:
    case_rows = []
    for name, fl in flights.items():
        for c, f in zip(cases, fl):
            if f is None:
                continue
            case_rows.append(
                {
                    "source": c.source,
                    "x": c.x,
                    "y": c.y,
                    "heading_deg": c.heading_deg,
                    "planner": name,
                    "outcome": f.outcome,
                    "landing_x": f.landing_point[0],
                    "landing_y": f.landing_point[1],
                    "landing_error_m": f.landing_error,
                    "flight_time_s": float(f.t[-1]),
                }
            )

    return case_rows


def _evaluation_method(labels, shield: bool, params: env.EnvParams, disturbance, plant: str = "4dof") -> str:
    how = (
        "95% bootstrap CIs (metrics.aggregate); crashes split by feasibility.unavoidable"
        if labels is not None
        else "95% bootstrap CIs (metrics.aggregate); no avoidable/unavoidable split (feasibility unavailable)"
    ) + ("; every planner flown through the safety shield (--no-shield: without)" if shield else "; no safety shield")
    if params.disturbance is not None:
        how += f"; under the disturbance '{disturbance.name}' (the same draws for every planner; docs/robustness.md)"
    if plant == "6dof":
        how += "; flown on the 6-DOF plant (docs/plant.md; crash labels of the 4-DOF model)"

    return how


def _case_figures(scenario: Scenario, cases, flights: dict[str, list], default_name: str, folder: Path) -> list[dict]:
    """The figure cases (Figs 10-17) for the default planner, compared with the others, and all case starts on one map."""
    figures: list[dict] = []
    # Per-case figures (Figs 10-17): the default planner alone.
    fig_cases = [i for i, c in enumerate(cases) if c.source.startswith("Fig")]
    for i in fig_cases:
        c = cases[i]
        path = f"{c.slug}.png"
        plots.plot_case(
            flights[default_name][i],
            scenario,
            folder / path,
            title=f"{scenario.name}, {c.label}",
            labels=[default_name],
        )
        figures.append(
            {
                "caption": f"{c.source} case, {scenario.name}: start ({c.x:g}, {c.y:g}), heading "
                f"{c.heading_deg:g}° (toward the target), planner {default_name}",
                "path": path,
            }
        )
    # Comparison (Figs 18-22 style): every planner on each figure case, when there are several.
    others = [n for n in flights if n != default_name]
    if others:
        for i in fig_cases:
            c = cases[i]
            names = [n for n in flights if flights[n][i] is not None]
            path = f"{c.slug}-compare.png"
            plots.plot_case(
                [flights[n][i] for n in names],
                scenario,
                folder / path,
                title=f"{scenario.name}, {c.label}: planners compared",
                labels=names,
            )
            figures.append(
                {
                    "caption": f"Comparison on the {c.source} case ({scenario.name}, heading "
                    f"{c.heading_deg:g}°): {', '.join(names)}",
                    "path": path,
                }
            )
    # All case starts on one map (Table 5 and the figure cases).
    path = f"{scenario.name}-cases.png"
    plots.plot_paths(
        flights[default_name],
        scenario,
        folder / path,
        title=f"{scenario.name}: {default_name} from the paper's case starts (heading toward the target)",
        labels=[c.label for c in cases],
    )
    figures.append(
        {
            "caption": f"All case starts of {scenario.name} (Figs 10-17 and Table 5), planner {default_name}",
            "path": path,
        }
    )
    return figures


def _failure_figure(scenario, r, fail, labels, tests: int, default_name: str, folder: Path):
    """(the failure record or None, its figure entries) for the default planner's failure case."""
    figures: list[dict] = []
    # Failure case (Figs 23-24).
    failure = None
    if fail.index >= 0:
        ff = paper_cases.flights_from_rollout(_take(r, slice(fail.index, fail.index + 1)), default_name)[0]
        path = f"{scenario.name}-failure.png"
        plots.plot_case(
            ff, scenario, folder / path, title=f"{scenario.name}, failure case: {fail.label}", labels=[default_name]
        )
        figures.append(
            {
                "caption": f"Failure case of {default_name} among the {tests} tests: {fail.label}"
                + (
                    ""
                    if labels is not None
                    else " (avoidability not labelled: parafoil_rl.evaluation.feasibility unavailable)"
                ),
                "path": path,
            }
        )
        failure = {
            "label": fail.label,
            "kind": fail.kind,
            "index": fail.index,
            "start": list(fail.start),
            "heading_deg": fail.heading_deg,
            "outcome": fail.outcome,
            "landing_error_m": fail.landing_error,
        }
    return failure, figures


def _start_and_reward_figures(scenario, tstarts, named, tests: int, folder: Path) -> list[dict]:
    """The test starts (Fig. 8) and, when the planners ship their training log, the reward curves (Fig. 9)."""
    figures: list[dict] = []
    # Starts (Fig. 8): the test starts, drawn from the training distribution.
    path = f"{scenario.name}-starts.png"
    plots.plot_training_starts(
        tstarts[:, :2],
        scenario,
        folder / path,
        title=f"{scenario.name}: {tests} random starts (the training start distribution)",
    )
    figures.append(
        {
            "caption": f"{tests} random starts of {scenario.name} drawn from the training start "
            "distribution (Fig. 8 style; the tests above)",
            "path": path,
        }
    )
    # Reward curves (Fig. 9), when the planners ship their training log.
    logs = {}
    for name, pl in named:
        csv_path = Path(pl.source).parent / "episodes.csv"
        if csv_path.is_file():
            logs.setdefault(_algo_of(name, pl.manifest), []).append(csv_path)
    if logs:
        path = f"{scenario.name}-reward.png"
        plots.plot_reward_curves(
            logs,
            folder / path,
            window=50,
            title=f"{scenario.name}: training return of the shipped planners (50-episode mean)",
        )
        figures.append(
            {
                "caption": f"Training return of the shipped planners on {scenario.name} (Fig. 9 style; "
                "one seed each, so no band)",
                "path": path,
            }
        )

    return figures


def _replay_html(scenario, cases, default_flights: list, default_name: str) -> str:
    """The interactive replay of the default planner's case flights, embedded in report.html."""
    import dataclasses

    from parafoil_rl.experiments import flight_view as replay

    replays = [
        dataclasses.replace(f, label=f"{c.source} ({c.x:g}, {c.y:g})")
        for c, f in zip(cases, default_flights)
        if f is not None
    ]
    replay_html = (
        replay.html_fragment(
            replays, scenario, f"{default_name} on the paper's case starts", dom_id=f"replay-{scenario.name}"
        )
        if replays
        else ""
    )
    return replay_html


def _take(r: rollout.Rollout, i: slice) -> rollout.Rollout:
    """The flights `i` (a slice) of a numpy rollout."""
    states = jax.tree_util.tree_map(lambda v: np.asarray(v)[:, i], r.states)
    return rollout.Rollout(
        states=states,
        actions=r.actions[:, i],
        rewards=r.rewards[:, i],
        alive=r.alive[:, i],
        outcome=r.outcome[i],
        landing_point=r.landing_point[i],
        landing_error=r.landing_error[i],
        returns=r.returns[i],
        overridden=r.overridden[:, i],
    )


# ---------------------------------------------------------------------------------------------
# The command


def _trained_on(manifest: dict) -> str | None:
    """What a planner was trained on, for the report: a scenario's name, or a generalist's ranges."""
    ranges = trained.generalist_ranges(manifest)
    if ranges:
        return f"a distribution of scenarios ({Path(ranges).name if ranges != 'default' else 'the shipped ranges'})"
    return (manifest.get("scenario") or {}).get("name")


def _shown_path(source: str) -> str:
    """A policy file as the report shows it: inside the package as zoo/NAME/policy, else relative
    to the working folder where it lies below it (no machine-absolute paths in a shared report)."""
    path = Path(source)
    parts = path.parts
    if trained.SHIPPED_DIR in parts:
        return str(Path(*parts[parts.index(trained.SHIPPED_DIR) :]))
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def _report(command: str, per: dict, sections: list[dict]) -> dict[str, Any]:
    """The report's record (report.json) before its timings."""
    return {
        "title": "parafoil-rl demo: the shipped planners on the paper's cases and random tests",
        "command": command,
        "created": _dt.datetime.now().isoformat(timespec="seconds"),
        "version": __version__,
        "wall_s": 0.0,
        "heading_rule": paper_cases.HEADING_RULE,
        "plant": sections[0]["plant"] if sections else "4dof",
        "notes": [
            "Landing rates LR10/LR20/LR50: share of all tests that land within 10/20/50 m; crashes count against them.",
            "Case starts are the paper's (Table 5, Figs 10-17) on env1 and env2, and "
            f"{paper_cases.DRAWN_CASES} random starts (the test distribution) on other scenarios; their headings are "
            "ours: " + paper_cases.HEADING_RULE + ".",
            f"Evaluation: {sections[0]['evaluation_method']}." if sections else "",
            "Plan any start yourself: parafoil-rl plan --scenario env1 --start 150 150 --heading 45 (--scenario takes a TOML file too).",
        ],
        "planners": [
            {
                "name": n,
                "algo": _algo_of(n, p.manifest),
                "seed": p.manifest.get("seed"),
                "episode": p.manifest.get("episode"),
                "scenario": _trained_on(p.manifest),
                "source": _shown_path(p.source),
            }
            for v in per.values()
            for n, p in v
        ],
        "scenarios": sections,
    }


def _print_sections(sections: list[dict]) -> None:
    """Each scenario's table and case flights on stdout."""
    for s in sections:
        print(f"\n{s['name']}: {s['tests']} random tests (seed {s['seed']}); {s['evaluation_method']}")
        print(s["table"])
        print(f"{s['name']}: the paper's case starts ({paper_cases.HEADING_RULE})")
        for c in s["cases"]:
            err = c["landing_error_m"]
            err = f"{err:6.2f} m" if err is not None and math.isfinite(err) else "     -  "
            print(
                f"  {c['source']:<8} ({c['x']:5.0f}, {c['y']:5.0f}) {c['heading_deg']:5.0f}°  "
                f"{c['planner']:<12} {c['outcome']:<12} error {err}"
            )
        if s["failure"]:
            print(f"  failure case: {s['failure']['label']}")


def _sections(jobs, folder: Path, tests, seed, log, ocp, shield, disturbance, workers, plant="4dof") -> list[dict]:
    """Each scenario's report section; with several workers, in child processes side by side (the
    scenarios share nothing, so the numbers are those of one process)."""
    n = min(len(jobs), workers or os.cpu_count() or 1)
    if n <= 1:
        return [
            run_scenario(s, _load(s, named), folder, tests, seed, log, ocp, shield, disturbance, plant)
            for s, named in jobs
        ]
    from concurrent.futures import ProcessPoolExecutor

    args = (folder, tests, seed, log.quiet, ocp, shield, disturbance, plant)
    with ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("spawn")) as pool:  # fork and JAX do not mix
        return list(pool.map(_section_in_child, jobs, *([a] * len(jobs) for a in args)))


def _load(scenario: Scenario, named: list[tuple[str, Path]]) -> list[tuple[str, trained.TrainedPlanner]]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return [(n, trained.load_planner(path, scenario)) for n, path in named]


def _section_in_child(job, folder, tests, seed, quiet, ocp, shield, disturbance, plant="4dof") -> dict:
    from parafoil_rl.experiments.compile_cache import enable_compile_cache

    enable_compile_cache()
    scenario, named = job
    return run_scenario(
        scenario, _load(scenario, named), folder, tests, seed, Progress(quiet), ocp, shield, disturbance, plant
    )


def run_demo(
    out: str | Path = "parafoil-report",
    tests: int = 1000,
    seed: int = 123,
    planners_dir: str | Path | None = None,
    scenarios: list[str] | None = None,
    ocp: bool = False,
    quiet: bool = False,
    command: str = "parafoil-rl demo",
    compile_cache: str | None = None,
    shield: bool | None = None,
    disturbance=None,
    workers: int | None = None,
    plant: str = "4dof",
) -> Path:
    """The demo report in `out` (see the command's help); `workers` processes fly the scenarios
    side by side (default: one per scenario, up to the machine's cores; 1: all in this process).
    `shield` None: on; `plant` "6dof" flies the 6-DOF plant (no shield: plant_rollout.shield_for)."""
    if tests < 1:
        raise ValueError(f"--tests must be >= 1, got {tests}")
    shield = plant_rollout.shield_for(plant, shield)  # a bad --plant fails here first
    disturbance = load_disturbance(disturbance)
    log = Progress(quiet)
    scens = [load_scenario(s) for s in (scenarios or SCENARIOS)]
    for s in scens:  # refused before any work, not by the kernel's OOM killer halfway
        rollout.check_batch(env.with_disturbance(env.make_params(s), disturbance), tests, extra=CASE_BATCH * 2)
    available = discover(planners_dir)
    where = str(planners_dir) if planners_dir else f"the package's {trained.SHIPPED_DIR}/ folder"
    check_required(available, scens, where)
    per = {s.name: planners_for(s, available, robust=not disturbance.is_calm) for s in scens}
    log(f"loaded {sum(len(v) for v in per.values())} planner(s): " + ", ".join(n for v in per.values() for n, _ in v))

    out = Path(out)
    if out.exists() and (not out.is_dir() or (any(out.iterdir()) and not (out / "report.json").exists())):
        raise ValueError(f"--out {out}: exists and is not an earlier demo report (no report.json); choose a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = files.temporary_folder(out.parent, out.name)  # removes what a killed demo left
    try:
        jobs = [(s, [(n, available[n]) for n, _ in per[s.name]]) for s in scens]
        sections = _sections(jobs, tmp, tests, seed, log, ocp, shield, disturbance, workers, plant)
        rep = _report(command, per, sections)
        _print_sections(sections)
        rep["wall_s"] = log.elapsed
        rep["process_wall_s"] = process_age()
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        rep["cpu_s"] = time.process_time() + children.ru_utime + children.ru_stime
        rep["compile_cache"] = compile_cache
        report.write_report(tmp, rep)
        old = None
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, old)
        os.replace(tmp, out)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    age = process_age()
    log(
        f"done in {log.elapsed:.1f} s"
        + (
            f" ({age:.1f} s since the process started, imports included; {time.process_time():.1f} s CPU)"
            if age
            else ""
        )
    )
    print(
        f"report: {out / 'report.md'} (also report.html, report.json and {sum(len(s['figures']) for s in sections)} "
        f"PNG figures in {out}/)"
    )
    return out
