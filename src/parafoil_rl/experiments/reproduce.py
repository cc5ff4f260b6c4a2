"""The paper comparison as a library call (`reproduce(ReproduceOptions)`): training, evaluation,
tables and figures. The `reproduce` command (app/reproduce.py) builds the options; its help
describes the groups and outputs."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from parafoil_rl.evaluation import metrics
from parafoil_rl.experiments.paper_cases import PAPER_TABLES
from parafoil_rl.files import write_json
from parafoil_rl.learn import agents
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import load_scenario
from parafoil_rl.sim.validate import file_name

VALIDATION_SEED, VALIDATION_TESTS = 7, 500
TEST_SEED = 123


@dataclass(frozen=True)
class Group:
    name: str
    algo: str
    scenario: str
    seeds: tuple[int, ...]
    overrides: dict[str, Any] = field(default_factory=dict)
    label: str = ""
    reward: str = "precision"  # the scenario's [reward] kind to train on


# The paper's recipe: its reward, every flight from the full height, 3000 episodes (Tables 3-4).
PAPER_RECIPE = {"start_altitude_min": 1.0, "start_reachable": False, "episodes": 3000}
# TD3 with ITD3's linear decay to 10%: the start std, chosen by a small sweep (docs/results.md)
TD3_DECAY_START_STD = 0.4
# Robust planners (docs/robustness.md): domain randomization from calm to twice `moderate`
ROBUST = {"disturbance": "moderate", "disturbance_level_min": 0.0, "disturbance_level_max": 2.0}


def plan_groups(quick: bool) -> list[Group]:
    """Our recipe (precision reward, exploring starts) for the three algorithms; the paper's
    recipe for the same three (Tables 3-4 as the paper defines them); the exploration ablation
    under the paper's recipe; and the control that separates ITD3's two changes over TD3 (its
    eq. 12 rule and its decay): TD3 with the same linear decay, under both recipes."""
    n5, n3 = ((0, 1), (0,)) if quick else ((0, 1, 2, 3, 4), (0, 1, 2))
    groups = []
    for sc in ("env1", "env2"):
        groups += [
            Group(f"itd3-{sc}", "itd3", sc, n5, label="ITD3"),
            Group(f"td3-{sc}", "td3", sc, n5, label="TD3"),
            Group(f"ddpg-{sc}", "ddpg", sc, n5, label="DDPG"),
        ]
    for sc in ("env1", "env2"):
        groups += [
            Group(f"itd3-paper-{sc}", "itd3", sc, n5, dict(PAPER_RECIPE), "ITD3", "paper"),
            Group(f"td3-paper-{sc}", "td3", sc, n5, dict(PAPER_RECIPE), "TD3", "paper"),
            Group(f"ddpg-paper-{sc}", "ddpg", sc, n3, dict(PAPER_RECIPE), "DDPG", "paper"),
        ]
    abl_seeds = (0,) if quick else (0, 1, 2)
    for std in (0.4, 2.0) if quick else (0.4, 1.0, 2.0):
        groups.append(
            Group(
                f"td3-std{std:g}-paper-env1",
                "td3",
                "env1",
                abl_seeds,
                {**PAPER_RECIPE, "exploration_std": std},
                label=f"TD3, fixed std {std:g}",
                reward="paper",
            )
        )
    if not quick:  # separates the eq. 12 rule from the decay that ITD3 adds on top of it
        groups.append(
            Group(
                "itd3-nodecay-paper-env1",
                "itd3",
                "env1",
                abl_seeds,
                {**PAPER_RECIPE, "noise_final_scale": 1.0},
                label="ITD3, eq. 12 without decay",
                reward="paper",
            )
        )
    for sc in ("env1", "env2"):  # ITD3 under domain randomization (shipped as itd3-robust-SC)
        groups.append(Group(f"itd3-robust-{sc}", "itd3", sc, n5, dict(ROBUST), label="ITD3, robust"))
    decay = {"exploration_std": TD3_DECAY_START_STD, "noise_final_scale": 0.1}
    groups += [
        Group("td3-decay-env1", "td3", "env1", n5, dict(decay), label="TD3 with ITD3's decay"),
        Group(
            "td3-decay-paper-env1",
            "td3",
            "env1",
            n5,
            {**PAPER_RECIPE, **decay},
            label="TD3 with ITD3's decay",
            reward="paper",
        ),
    ]
    # learning guided by the OCP: our recipe with OCP demonstrations in the replay buffer
    # (learn/demonstrations.py; the files are results/demonstrations/SC, made by its command)
    for sc in ("env1", "env2"):
        demos = {"demonstrations": f"results/demonstrations/{sc}"}
        groups.append(Group(f"itd3-ocpdemos-{sc}", "itd3", sc, n5, demos, label="ITD3 + OCP demonstrations"))
    # the same, demonstrated with 10 m of extra clearance from zones and edges (--margin 10)
    demos = {"demonstrations": "results/demonstrations/env1-margin10"}
    groups.append(
        Group(
            "itd3-ocpdemos-margin-env1", "itd3", "env1", n5[:2], demos, label="ITD3 + OCP demonstrations, 10 m margin"
        )
    )
    return groups


def _check_same_config(run_dir: Path, wanted: agents.AgentConfig) -> None:
    """Refuse to reuse (skip or resume) a run that was trained with another configuration."""
    path = run_dir / "config.json"
    if not path.exists():
        return
    try:
        saved = json.loads(path.read_text())["config"]
    except (json.JSONDecodeError, KeyError, TypeError):
        raise ValueError(f"{path}: not a run config; remove {run_dir} to retrain it") from None
    # an option added after the run was trained counts as its default (the run did not use it)
    defaults = agents.AgentConfig().to_dict()
    diff = {k: (saved.get(k), v) for k, v in wanted.to_dict().items() if saved.get(k, defaults.get(k)) != v}
    if diff:
        shown = ", ".join(f"{k}: ran {a!r}, wanted {b!r}" for k, (a, b) in list(diff.items())[:4])
        raise ValueError(
            f"{run_dir} was trained with another configuration ({shown}); use another --runs folder or remove it"
        )


def train_all(
    groups: list[Group],
    runs: Path,
    episodes: int | None,
    workers: int,
    extra: dict[str, Any],
    progress: bool = True,
    ray_address: str | None = None,
    eval_every: int | None = None,
) -> None:
    """Every unfinished seed of every group in one pool, so no core idles between groups.
    Finished seeds are skipped; interrupted ones resume from their last checkpoint."""
    from parafoil_rl.experiments.sweeps import run_jobs, seed_job

    jobs = []
    for g in groups:
        overrides = {**g.overrides, **extra}
        sets = [f"{k}={json.dumps(v) if not isinstance(v, str) else v}" for k, v in overrides.items()]
        n_episodes = episodes if episodes is not None else agents.load_config(g.algo, overrides).episodes
        scenario = load_scenario(g.scenario)
        for s in g.seeds:
            run_dir = runs / g.name / f"seed_{s}"
            _check_same_config(run_dir, agents.load_config(g.algo, {**overrides, "episodes": n_episodes, "seed": s}))
            if (run_dir / "train_summary.json").exists():
                continue
            jobs.append(
                seed_job(g.algo, scenario, s, run_dir, n_episodes, sets, reward=g.reward, eval_every=eval_every)
            )
    where = f"as Ray tasks ({ray_address or 'local Ray'})" if ray_address is not None else f"{workers} at a time"
    print(f"[train] {len(jobs)} runs to do, {where}", flush=True)
    failed = run_jobs(jobs, workers, progress=progress, desc="reproduce", ray_address=ray_address)
    if failed:
        raise RuntimeError("training failed: " + ", ".join(j.label for j in failed) + " (see their train.log)")


def _evaluate_group(g: Group, runs: Path, tests: int) -> dict[str, Any]:
    from parafoil_rl.evaluation.evaluate import evaluate

    scenario = load_scenario(g.scenario)
    models = [str(runs / g.name / f"seed_{s}") for s in g.seeds]
    # the paper's tables: the planners alone (no shield), the seeds pooled into one row
    result = evaluate(models, scenario, tests, TEST_SEED, shield=False).to_dict()
    val = evaluate(models, scenario, min(VALIDATION_TESTS, tests), VALIDATION_SEED, shield=False).to_dict()
    # Best seed on the validation starts: LR10 minus twice the avoidable crash rate (an avoidable
    # crash counts as two misses), then the lower mean error. Never chosen on the test starts.
    score = [
        (m["lr10"] - 2.0 * m["avoidable_crash_rate"], -np.nan_to_num(m["mean_landing_error_m"], nan=1e9))
        for m in val["per_model"]
    ]
    best = max(range(len(models)), key=lambda i: score[i])
    result["run_dirs"] = models
    result["best_seed"] = g.seeds[best]
    result["best_model"] = models[best]
    result["validation"] = {"seed": VALIDATION_SEED, "tests": val["tests"], "per_model": val["per_model"]}
    result["group"] = {
        "name": g.name,
        "algo": g.algo,
        "seeds": list(g.seeds),
        "overrides": g.overrides,
        "label": g.label,
        "reward": g.reward,
    }
    return result


def _policy_fingerprint(g: Group, runs: Path) -> list[str]:
    """The checksums of the group's policies, from their manifests."""
    from parafoil_rl.policy import checkpoint as ckpt

    return [ckpt.read_manifest(runs / g.name / f"seed_{s}" / "policy")["sha256"] for s in g.seeds]


def _cached_eval(path: Path, fingerprint: list[str], tests: int) -> dict | None:
    """An earlier evaluation of exactly these policies on the same number of tests, if any."""
    try:
        r = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if r.get("policy_sha256") != fingerprint or r.get("tests") != tests or r.get("seed") != TEST_SEED:
        return None
    return r


LOG_DIGITS = 6  # significant digits of the floats in the committed per-episode logs


def compact_log(src: Path, dst: Path) -> Path:
    """A run's episodes.csv as committed (OUT/logs): every float cut to LOG_DIGITS significant
    digits (the run logs float32 at full repr), gzipped with no name or time in the header, so the
    same log always gives the same bytes. Read back with files.open_text; the run's own log is kept."""
    import csv
    import gzip
    import io

    from parafoil_rl.files import atomic_write, open_text

    def short(v: str) -> str:
        if "." not in v:  # integers, outcomes, the header
            return v
        try:
            cut = format(float(v), f".{LOG_DIGITS}g")
        except ValueError:
            return v
        return cut if len(cut) < len(v) else v

    with open_text(src, newline="") as f:
        rows = list(csv.reader(f))
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([short(v) for v in row] for row in rows)
    return atomic_write(dst, gzip.compress(buf.getvalue().encode(), 9, mtime=0))


def _copy_logs(g: Group, runs: Path, out: Path) -> None:
    """Every seed's logs to OUT/logs/GROUP/seed_N and its final policy to OUT/policies/GROUP/seed_N
    (small; loadable with --model). Replay buffers and checkpoints stay in the runs folder."""
    for s in g.seeds:
        src = runs / g.name / f"seed_{s}"
        for folder, names in (
            ("logs", ("episodes.csv", "config.json", "train_summary.json")),
            ("policies", ("policy.npz", "policy.json")),
        ):
            dst = out / folder / g.name / f"seed_{s}"
            dst.mkdir(parents=True, exist_ok=True)
            for name in names:
                if name == "episodes.csv" and (src / name).exists():
                    compact_log(src / name, dst / "episodes.csv.gz")
                    (dst / name).unlink(missing_ok=True)  # an older plain copy would shadow the new one
                elif (src / name).exists():
                    shutil.copy2(src / name, dst / name)
        policy_json = out / "policies" / g.name / f"seed_{s}" / "policy.json"
        if policy_json.exists():  # a case the tests fly again (the JSON's checksum covers only the npz)
            manifest = json.loads(policy_json.read_text())
            manifest["check_case"] = check_case(src / "policy", g.scenario)
            manifest["group"] = g.name
            policy_json.write_text(json.dumps(manifest, indent=2))


def _cell(agg: dict, key: str, percent: bool) -> str:
    return metrics.format_cell(agg[key], percent)


def _algorithm_tables(results: dict[str, dict], suffix: str, recipe: str) -> list[str]:
    """Tables 3 and 4 (one per scenario) for the groups ALGO{suffix}-SCENARIO."""
    lines = []
    for sc, table in (("env1", "Table 3"), ("env2", "Table 4")):
        if not any(f"{a}{suffix}-{sc}" in results for a in ("ddpg", "td3", "itd3")):
            continue
        lines += [
            f"## {table}: {sc}, {recipe}",
            "",
            "Without the safety shield (the planners alone, as the paper measures them).",
            "",
            "| algorithm | seeds | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error | paper LR10 / LR20 / LR50 / crash / error |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for algo in ("ddpg", "td3", "itd3"):
            r = results.get(f"{algo}{suffix}-{sc}")
            if r is None:
                continue
            agg = r["aggregate"]
            p = PAPER_TABLES[sc][algo]
            crash = f"{_cell(agg, 'crash_rate', True)} ({_cell(agg, 'avoidable_crash_rate', True)} / {_cell(agg, 'unavoidable_crash_rate', True)})"
            lines.append(
                f"| {algo.upper()} | {len(r['models'])} | {_cell(agg, 'lr10', True)} | {_cell(agg, 'lr20', True)} | "
                f"{_cell(agg, 'lr50', True)} | {crash} | {_cell(agg, 'mean_landing_error_m', False)} | "
                f"{p[0]:.0%} / {p[1]:.0%} / {p[2]:.0%} / {p[3]:.0%} / {p[4]} m |"
            )
        lines.append("")
        lines.append("Per seed (LR10, mean error, avoidable crash):")
        lines.append("")
        for algo in ("ddpg", "td3", "itd3"):
            r = results.get(f"{algo}{suffix}-{sc}")
            if r is None:
                continue
            per = "; ".join(
                f"seed {s}: {m['lr10']:.1%}, {metrics.format_cell(m['mean_landing_error_m'], False)}, "
                f"{m['avoidable_crash_rate']:.1%}"
                for s, m in zip(r["group"]["seeds"], r["per_model"])
            )
            lines.append(f"- {algo.upper()}: {per}")
        lines.append("")
    return lines


def _ablation_rows(results: dict[str, dict], rows: list[tuple[str, str]]) -> list[str]:
    """One table row per (label, group) present in `results`, then a blank line."""
    lines = []
    for label, name in rows:
        r = results.get(name)
        if r is None:
            continue
        agg = r["aggregate"]
        crash = f"{_cell(agg, 'crash_rate', True)} ({_cell(agg, 'avoidable_crash_rate', True)} / {_cell(agg, 'unavoidable_crash_rate', True)})"
        lines.append(
            f"| {label} | {len(r['models'])} | {_cell(agg, 'lr10', True)} | {_cell(agg, 'lr20', True)} | "
            f"{_cell(agg, 'lr50', True)} | {crash} | {_cell(agg, 'mean_landing_error_m', False)} |"
        )
    return lines + [""]


def write_results(
    out: Path, results: dict[str, dict], groups: list[Group], runs: Path, quick: bool, command: str, commit: str
) -> Path:
    lines = [
        "# Results" + (" (quick pipeline check: NOT the paper budget)" if quick else ""),
        "",
        f"Produced by `{command}` at commit `{commit}`. Each cell: mean over training seeds with a 95%",
        f"hierarchical bootstrap CI (seeds, then tests), from {next(iter(results.values()))['tests']} test starts",
        f"per model (seed {TEST_SEED}); every model flies the same starts. Crash rates are split into",
        "avoidable / unavoidable starts (docs/design.md, 'Unavoidable starts'). The paper's numbers are",
        "one training run scored on 100 tests.",
        "",
    ]
    recipes = (
        ("", "our recipe (precision reward, exploring starts)"),
        ("-paper", "the paper's recipe (its reward, full-height starts, 3000 episodes)"),
    )
    for suffix, recipe in recipes:
        lines += _algorithm_tables(results, suffix, recipe)
    abl = [g for g in groups if g.name.startswith("td3-std") or g.name == "itd3-nodecay-paper-env1"]
    if abl:
        lines += [
            "## Ablation: fixed exploration std against ITD3's reward-set std (env1, the paper's recipe)",
            "",
            "| exploration | seeds | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error |",
            "|---|---|---|---|---|---|---|",
        ]
        rows = (
            [("TD3, fixed std 0.1", "td3-paper-env1")]
            + [(g.label, g.name) for g in abl]
            + [("TD3, std 0.4 with ITD3's decay", "td3-decay-paper-env1"), ("ITD3 (eq. 12 + decay)", "itd3-paper-env1")]
        )
        lines += _ablation_rows(results, rows)
    decay_rows = [
        ("TD3, fixed std 0.1", "td3-env1"),
        (f"TD3, std {TD3_DECAY_START_STD:g} with ITD3's decay", "td3-decay-env1"),
        ("ITD3 (eq. 12 + decay)", "itd3-env1"),
    ]
    if any(name in results for _, name in decay_rows):
        lines += [
            "## Which part of ITD3 earns its advantage (env1, our recipe)",
            "",
            "| exploration | seeds | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += _ablation_rows(results, decay_rows)
    demo_rows = [
        (f"{label}, {sc}", name)
        for sc in ("env1", "env2")
        for label, name in (
            ("ITD3", f"itd3-{sc}"),
            ("ITD3 + OCP demonstrations", f"itd3-ocpdemos-{sc}"),
            ("ITD3 + OCP demonstrations, 10 m margin", f"itd3-ocpdemos-margin-{sc}"),
        )
    ]
    if any(name in results for _, name in demo_rows if "ocpdemos" in name):
        lines += [
            "## Learning guided by the OCP: demonstrations in the replay buffer (our recipe)",
            "",
            "| recipe | seeds | LR10 | LR20 | LR50 | crash (avoidable / unavoidable) | mean error |",
            "|---|---|---|---|---|---|---|",
        ]
        lines += _ablation_rows(results, demo_rows)
    lines += table5_lines(results)
    figs = sorted((out / "figures").glob("*.png")) if (out / "figures").is_dir() else []
    if figs:
        lines += [
            "## Figures",
            "",
            "Generated by this command into `figures/` (case starts: heading toward the target,",
            "rounded to a whole degree; the paper gives no headings).",
            "",
        ]
        lines += [f"- [{f.stem}](figures/{f.name})" for f in figs]
        lines.append("")
    path = out / "results.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def table5_lines(results: dict[str, dict]) -> list[str]:
    """Table 5: landing error of the best seed of each algorithm from the paper's case starts."""
    from parafoil_rl.experiments import paper_cases
    from parafoil_rl.policy.store import load_planner

    lines = [
        "## Table 5: the paper's case starts (best seed of each algorithm)",
        "",
        f"Heading rule: {paper_cases.HEADING_RULE}. Landing error in m; 'crash' where the flight crashed.",
        "",
        "| scenario | start | heading | DDPG | TD3 | ITD3 |",
        "|---|---|---|---|---|---|",
    ]
    any_row = False
    for sc in ("env1", "env2"):
        scenario = load_scenario(sc)
        planners = {
            a: load_planner(results[f"{a}-{sc}"]["best_model"], scenario)
            for a in ("ddpg", "td3", "itd3")
            if f"{a}-{sc}" in results
        }
        if not planners:
            continue
        for case in paper_cases.paper_cases(scenario, "table5"):
            cells = []
            for a in ("ddpg", "td3", "itd3"):
                if a not in planners:
                    cells.append("-")
                    continue
                f = paper_cases.fly_cases(planners[a], planners[a].params_for(scenario), [case])[0]
                cells.append(f"{f.landing_error:.1f}" if f.landed else f.outcome.replace("_", " "))
            lines.append(f"| {sc} | ({case.x:g}, {case.y:g}) | {case.heading_deg:g}° | " + " | ".join(cells) + " |")
            any_row = True
    lines.append("")
    return lines if any_row else []


def make_figures(out: Path, results: dict[str, dict], runs: Path) -> list[Path]:
    """Figs 8-24 from the runs and the best seed of each group."""
    from parafoil_rl.policy.store import load_planner

    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    made: list[Path] = []
    for sc in ("env1", "env2"):
        scenario = load_scenario(sc)
        made += _training_figures(results, sc, scenario, fig_dir)
        planners = {
            algo: load_planner(results[f"{algo}-{sc}"]["best_model"], scenario)
            for algo in ("ddpg", "td3", "itd3")
            if f"{algo}-{sc}" in results
        }
        if planners:
            made += _case_figures(planners, sc, scenario, fig_dir)
        if "itd3" in planners:
            made += _test_failure_figure(planners["itd3"], sc, scenario, fig_dir)
    return made


def _training_figures(results: dict[str, dict], sc: str, scenario, fig_dir: Path) -> list[Path]:
    """Fig. 8 (training starts of the best ITD3 seed) and Fig. 9 (reward curves over seeds)."""
    from parafoil_rl.experiments import plots
    from parafoil_rl.files import open_text

    made: list[Path] = []
    # Fig. 8: training starts of the best ITD3 seed.
    if f"itd3-{sc}" in results:
        best = Path(results[f"itd3-{sc}"]["best_model"])
        with open_text(best / "episodes.csv") as f:
            rows = np.genfromtxt(f, delimiter=",", names=True)
        made.append(
            plots.plot_training_starts(
                np.stack([rows["start_x"], rows["start_y"]], -1),
                scenario,
                fig_dir / f"fig08-training-starts-{sc}.png",
                title=f"{sc}: starts of {len(rows)} training episodes (ITD3 seed {results[f'itd3-{sc}']['best_seed']})",
            )
        )
    # Fig. 9: reward curves over seeds.
    curves = {
        r["group"]["label"]: r["run_dirs"] for k, r in results.items() if k in (f"ddpg-{sc}", f"td3-{sc}", f"itd3-{sc}")
    }
    if curves:
        made.append(
            plots.plot_reward_curves(
                curves,
                fig_dir / f"fig09-reward-{sc}.png",
                title=f"{sc}: mean episode return over seeds (band: 95% CI)",
            )
        )
    return made


def _case_figures(planners: dict, sc: str, scenario, fig_dir: Path) -> list[Path]:
    """The paper's figure cases (ITD3), Table 5's cases and its failure starts (Figs 23-24), every algorithm."""
    from parafoil_rl.experiments import paper_cases, plots

    made: list[Path] = []
    if "itd3" in planners:
        for case in paper_cases.paper_cases(scenario, "figures"):
            flight = paper_cases.fly_cases(
                planners["itd3"], planners["itd3"].params_for(scenario), [case], label="ITD3"
            )[0]
            tag = case.source.replace(". ", "").lower()
            made.append(
                plots.plot_case(flight, scenario, fig_dir / f"{tag}-itd3-{sc}.png", title=f"ITD3, {sc}, {case.label}")
            )
    for i, case in enumerate(paper_cases.paper_cases(scenario, "table5")):
        flights = [
            paper_cases.fly_cases(p, p.params_for(scenario), [case], label=a.upper())[0] for a, p in planners.items()
        ]
        made.append(
            plots.plot_case(
                flights,
                scenario,
                fig_dir / f"table5-case{i + 1}-{sc}.png",
                title=f"{sc}, {case.label}",
                labels=[a.upper() for a in planners],
            )
        )
    for case in paper_cases.paper_cases(scenario, "failures"):  # Figs 23-24: the paper's own failure starts
        flights = [
            paper_cases.fly_cases(p, p.params_for(scenario), [case], label=a.upper())[0] for a, p in planners.items()
        ]
        tag = case.source.replace(". ", "").lower()
        made.append(
            plots.plot_case(
                flights,
                scenario,
                fig_dir / f"{tag}-{sc}.png",
                title=f"{sc}, {case.label}",
                labels=[a.upper() for a in planners],
            )
        )
    return made


def _test_failure_figure(best, sc: str, scenario, fig_dir: Path) -> list[Path]:
    """A failure of ITD3 among the test starts (an avoidable crash, else the worst landing)."""
    from parafoil_rl.evaluation import rollout
    from parafoil_rl.evaluation.evaluate import draw_test_starts
    from parafoil_rl.evaluation.feasibility import unavoidable
    from parafoil_rl.experiments import paper_cases, plots

    made: list[Path] = []
    params = env.make_params(scenario)
    starts = draw_test_starts(params, 1000, TEST_SEED)
    r = rollout.fly(best.apply, best.params, best.params_for(scenario), starts)
    fail = paper_cases.find_failure(
        np.asarray(r.outcome), np.asarray(r.landing_error), starts, unavoidable(starts, params)
    )
    if fail.index >= 0:
        flight = paper_cases.fly_starts(
            best.apply, best.params, best.params_for(scenario), np.asarray([fail.start]), label="ITD3"
        )[0]
        made.append(
            plots.plot_case(
                flight,
                scenario,
                fig_dir / f"failure-itd3-{sc}.png",
                title=f"ITD3 failure case, {sc}: {fail.label}",
            )
        )
    return made


# --ship-as: among the seeds within this many LR10 points of the best (validation starts, shield
# on), the lowest mean error. The shield takes the avoidable crashes away, so what is left to
# choose on is precision; LR10 alone would pick on differences of a few starts.
SHIP_LR10_WINDOW = 0.01


def pick_shielded(g: Group, runs: Path) -> tuple[int, dict[str, Any]]:
    """The seed of `g` to ship to users who fly with the safety shield (the default of `plan` and
    `demo`), chosen on the validation starts; and that validation's record."""
    from parafoil_rl.evaluation.evaluate import evaluate

    models = [str(runs / g.name / f"seed_{s}") for s in g.seeds]
    val = evaluate(models, load_scenario(g.scenario), VALIDATION_TESTS, VALIDATION_SEED, shield=True).to_dict()
    record = {"seed": VALIDATION_SEED, "tests": val["tests"], "shield": True, "per_model": val["per_model"]}
    return g.seeds[precise_within(val["per_model"])], record


def precise_within(per_model: list[dict], window: float = SHIP_LR10_WINDOW) -> int:
    """Index of the lowest mean error among the models within `window` of the best LR10."""
    best_lr10 = max(m["lr10"] for m in per_model)
    near = [i for i, m in enumerate(per_model) if m["lr10"] >= best_lr10 - window]
    return min(near, key=lambda j: np.nan_to_num(per_model[j]["mean_landing_error_m"], nan=1e9))


def ship(
    results: dict[str, dict], dest_root: Path, command: str, commit: str, ship_as: dict[str, str] | None = None
) -> list[str]:
    """Copy the best seed of each algorithm and scenario into the package's planners folder.
    With `ship_as` ({group: name}), only those groups, each under its name, picked for shielded
    flight (`pick_shielded`, the seed in the result's `ship_seed`)."""
    from parafoil_rl.policy import checkpoint as ckpt
    from parafoil_rl.policy.store import load_planner

    shipped = []
    for group, r in results.items():
        if ship_as is not None:
            if group not in ship_as:
                continue
            name = ship_as[group]
            r = {
                **r,
                "best_seed": r["ship_seed"],
                "best_model": r["run_dirs"][r["group"]["seeds"].index(r["ship_seed"])],
            }
        else:
            name = group
            if name.startswith(("td3-std", "td3-decay", "itd3-nodecay", "itd3-ocpdemos")):
                continue  # ablation arms are measured, not shipped
        src = Path(r["best_model"]) / "policy"
        scenario_name = r.get("scenario") or group.split("-")[-1]
        dest = dest_root / name
        dest.mkdir(parents=True, exist_ok=True)
        planner = load_planner(src)
        manifest = {k: v for k, v in planner.manifest.items() if k not in ("arrays", "sha256")}
        manifest.update(
            {
                "shipped_name": name,
                "command": command,
                "commit": commit,
                "trained_by": f"parafoil-rl train --algo {r['group']['algo']} --scenario {scenario_name} "
                f"--reward {r['group'].get('reward', 'precision')} --seed {r['best_seed']}"
                + "".join(f" --set {k}={v}" for k, v in r["group"]["overrides"].items()),
                "reward_kind": r["group"].get("reward", "precision"),
                "selected_on": f"validation starts seed {VALIDATION_SEED}, {r['validation']['tests']} tests"
                + (
                    f", shield on: the lowest mean error within {SHIP_LR10_WINDOW:.0%} LR10 of the best"
                    if ship_as is not None
                    else ""
                ),
                "group": group,
                "metrics": {k: r["per_model"][r["group"]["seeds"].index(r["best_seed"])][k] for k in metrics.METRICS},
                "metrics_tests": r["tests"],
                "metrics_seed": TEST_SEED,
            }
        )
        manifest["check_case"] = check_case(src, scenario_name)
        ckpt.save(dest / "policy", planner.params, manifest)
        shipped.append(name)
    return shipped


def check_case(policy_stem: Path, scenario_name: str) -> dict[str, Any]:
    """The paper case start this planner lands best, recorded so a test can fly it again."""
    from parafoil_rl.experiments import paper_cases
    from parafoil_rl.policy.store import load_planner

    scenario = load_scenario(scenario_name)
    planner = load_planner(policy_stem, scenario)
    cases = paper_cases.paper_cases(scenario, "all")
    flights = paper_cases.fly_cases(planner, planner.params_for(scenario), cases)
    landed = [(f.landing_error, c) for f, c in zip(flights, cases) if f.landed]
    if not landed:
        return {}
    _, case = min(landed, key=lambda t: t[0])
    # recorded as the test flies it, alone: a batch of every case is another compiled program,
    # whose float32 rounding a closed-loop flight can carry beyond the test's 0.01 m
    alone = _fly_start(planner, scenario, (case.x, case.y, math.radians(case.heading_deg)))
    return {
        "source": case.source,
        "start": [case.x, case.y],
        "heading_deg": case.heading_deg,
        "outcome": alone.outcome,
        "landing_error_m": float(alone.landing_error),
    }


def _fly_start(planner, scenario, start):
    """The flight of `planner` on `scenario` from one start (x, y, heading in rad), as a batch of one."""
    from parafoil_rl.experiments import paper_cases

    return paper_cases.fly_starts(planner.apply, planner.params, planner.params_for(scenario), np.asarray([start]))[0]


def fly_check_case(policy_json: Path, case: dict[str, Any]):
    """The flight of the policy at `policy_json` from `case` (a `check_case` record), on the
    scenario its manifest names: what tests/policy/test_committed_policies.py holds it to."""
    from parafoil_rl.policy.store import load_planner

    manifest = json.loads(Path(policy_json).read_text(encoding="utf-8"))
    scenario = load_scenario(manifest["scenario"]["name"])
    planner = load_planner(Path(policy_json).parent, scenario)
    return _fly_start(planner, scenario, (case["start"][0], case["start"][1], math.radians(case["heading_deg"])))


@dataclass(frozen=True)
class ReproduceOptions:
    """What `parafoil-rl reproduce` runs; every field is the command's flag of the same name."""

    quick: bool = False
    """small budget (60 episodes, fewer seeds, 200 tests)"""
    out: str | None = None
    """output folder (default results/ or results-quick/)"""
    runs: str | None = None
    """where training runs go (default runs/reproduce[-quick])"""
    tests: int | None = None
    """test starts per model (default 1000; quick 200)"""
    episodes: int | None = None
    """override the training budget of every group"""
    workers: int | None = None
    """parallel training processes (default: cores)"""
    seeds: tuple[int, ...] | None = None
    """only these seeds of each group (default: all)"""
    only: tuple[str, ...] | None = None
    """only these groups"""
    overrides: tuple[str, ...] = ()
    """KEY=VALUE settings for every group's training (`--set`)"""
    skip_train: bool = False
    """evaluate and plot existing runs only"""
    progress: bool = True
    """a progress bar (on a terminal only)"""
    ship: str | None = None
    """also copy the best seed of each group into SHIP/NAME/policy.*"""
    ship_as: tuple[str, ...] = ()
    """GROUP=NAME: ship GROUP under NAME, its seed picked on validation starts with the shield"""
    ray: str | None = None
    """run the training as Ray tasks (an address, or "" for a local instance)"""
    eval_every: int | None = None
    """episodes between each training run's evaluations, and one at its end (None: train's default; 0: none)"""
    command: str = "parafoil-rl reproduce"
    """the command line recorded in the results"""


def _check_options(o: ReproduceOptions, groups: list[Group]) -> None:
    for flag, value in (("--episodes", o.episodes), ("--tests", o.tests), ("--workers", o.workers)):
        if value is not None and value < 1:
            raise ValueError(f"{flag} must be >= 1, got {value}")
    if o.eval_every is not None and o.eval_every < 0:
        raise ValueError(f"--eval-every must be >= 0 (0: no evaluation), got {o.eval_every}")
    for item in o.ship_as:
        group, _, name = item.partition("=")
        if not o.ship or not name or group not in {g.name for g in groups} or (o.only and group not in o.only):
            raise ValueError(
                f"--ship-as {item}: needs --ship DIR and GROUP=NAME with GROUP one of the groups run (--only)"
            )
        file_name("--ship-as", "NAME", name)  # it becomes the folder SHIP/NAME: never a path


def _select_groups(o: ReproduceOptions, groups: list[Group], runs: Path) -> list[Group]:
    """The groups and seeds asked for: --only, --seeds, and with --skip-train the finished seeds."""
    if o.only:
        unknown = set(o.only) - {g.name for g in groups}
        if unknown:
            raise ValueError(f"--only: unknown group(s) {sorted(unknown)}; known: {[g.name for g in groups]}")
        groups = [g for g in groups if g.name in o.only]
    if o.seeds:  # a subset of every group's seeds (e.g. what a shorter session could train)
        groups = [dataclasses.replace(g, seeds=tuple(s for s in g.seeds if s in o.seeds)) for g in groups]
        groups = [g for g in groups if g.seeds]
    if o.skip_train:  # evaluate what was trained: the finished seeds of each group
        done = [
            dataclasses.replace(
                g, seeds=tuple(s for s in g.seeds if (runs / g.name / f"seed_{s}" / "train_summary.json").exists())
            )
            for g in groups
        ]
        groups = [g for g in done if g.seeds]
        if not groups:
            raise ValueError(f"--skip-train: no finished run under {runs} for the groups asked")
    return groups


def _evaluate_all(groups: list[Group], runs: Path, out: Path, tests: int, extra: dict) -> dict[str, dict]:
    """Every group's evaluation JSON (reused when its policies are unchanged), and its logs copied."""
    results = {}
    (out / "eval").mkdir(parents=True, exist_ok=True)
    for g in groups:
        fingerprint = _policy_fingerprint(g, runs)
        cached = _cached_eval(out / "eval" / f"{g.name}.json", fingerprint, tests)
        if cached is not None:
            print(f"[evaluate] {g.name}: unchanged policies, reusing {out / 'eval' / (g.name + '.json')}", flush=True)
            results[g.name] = cached
            continue
        print(f"[evaluate] {g.name}: {len(g.seeds)} seeds x {tests} tests", flush=True)
        r = _evaluate_group(g, runs, tests)
        r["group"]["overrides"] = {**g.overrides, **extra}
        r["policy_sha256"] = fingerprint
        results[g.name] = r
        write_json(out / "eval" / f"{g.name}.json", r)
        _copy_logs(g, runs, out)
    return results


def reproduce(o: ReproduceOptions) -> Path:
    """Train (unless `skip_train`), evaluate, plot and write the comparison; returns results.md."""
    from parafoil_rl.experiments.processes import children_die_with_me
    from parafoil_rl.learn.settings import parse_overrides
    from parafoil_rl.learn.training_run import git_commit

    groups = plan_groups(o.quick)
    _check_options(o, groups)
    out = Path(o.out or ("results-quick" if o.quick else "results"))
    runs = Path(o.runs or ("runs/reproduce-quick" if o.quick else "runs/reproduce"))
    tests = o.tests if o.tests is not None else (200 if o.quick else 1000)
    episodes = o.episodes if o.episodes is not None else (60 if o.quick else None)
    extra = parse_overrides(list(o.overrides))
    if o.quick:
        extra = {"warmup_steps": 1000, "buffer_size": 20000, **extra}
    groups = _select_groups(o, groups, runs)
    commit = git_commit()
    out.mkdir(parents=True, exist_ok=True)
    if not o.skip_train:
        with children_die_with_me():  # SIGTERM / SIGINT: the training children go too
            train_all(
                groups,
                runs,
                episodes,
                o.workers or os.cpu_count() or 1,
                extra,
                o.progress,
                ray_address=o.ray,
                eval_every=o.eval_every,
            )
    results = _evaluate_all(groups, runs, out, tests, extra)
    figs = make_figures(out, results, runs)
    print(f"[figures] {len(figs)} in {out / 'figures'}")
    path = write_results(out, results, groups, runs, o.quick, o.command, commit)
    print(f"[report] {path}")
    if o.ship:
        ship_as = None
        if o.ship_as:
            ship_as = dict(item.split("=", 1) for item in o.ship_as)
            by_name = {g.name: g for g in groups}
            for group in ship_as:
                seed, record = pick_shielded(by_name[group], runs)
                results[group]["ship_seed"], results[group]["validation_shield"] = seed, record
        print(f"[ship] {ship(results, Path(o.ship), o.command, commit, ship_as)} -> {o.ship}")
    return out / "results.md"
