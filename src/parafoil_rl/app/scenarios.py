"""Sample scenarios from the distribution of the generalist planner, and draw a scenario.

    parafoil-rl scenarios sample --count 20 --seed 5 --out my-scenarios/   # ordinary scenario TOML files
    parafoil-rl scenarios sample --count 5 --ranges my_ranges.toml --out s/  # your own ranges
    parafoil-rl scenarios show my-scenarios/sampled-5-0003.toml          # a top view as PNG
    parafoil-rl scenarios check my.toml                                  # inside the ranges?

The ranges (area sides, target inset, zones, radii, start altitude, wind) are in the shipped
`sim/scenario_ranges.toml` (docs/generalist.md); the same seed gives the same scenarios.
"""

from __future__ import annotations

import warnings
from pathlib import Path

from parafoil_rl.app import grammar
from parafoil_rl.sim import sampler
from parafoil_rl.sim.scenario import load_scenario

MAX_SAMPLES = 100_000


def configure_cli(p) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    s = sub.add_parser("sample", help="write N sampled scenarios as TOML files")
    s.add_argument("--count", type=int, default=10, help="how many (default 10)")
    grammar.deprecated(s, "--n", "--count", dest="count", type=int)
    grammar.add_seed(s, "the draw")
    s.add_argument("--out", required=True, help="folder for the files (created)")
    s.add_argument("--ranges", default=None, help="a ranges TOML file (default: the shipped ranges)")
    s.add_argument("--png", action="store_true", help="also draw each one (FILE.png beside FILE.toml)")
    v = sub.add_parser("show", help="draw a scenario file as PNG")
    v.add_argument("file", help="scenario name or TOML path")
    v.add_argument("--out", default=None, help="PNG path (default: beside the file, .png)")
    c = sub.add_parser("check", help="warn where a scenario lies outside the ranges")
    c.add_argument("file", help="scenario name or TOML path")
    c.add_argument("--ranges", default=None, help="a ranges TOML file (default: the shipped ranges)")


def _draw(scenario, path: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from parafoil_rl.sim.render import draw_scenario

    fig = Figure(figsize=(5, 5), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    draw_scenario(ax, scenario)
    w = scenario.wind
    ax.set_title(
        f"{scenario.name}: {len(scenario.zones)} zones, start {scenario.altitude:.0f} m, "
        f"wind ({w[0]:.1f}, {w[1]:.1f}) m/s",
        fontsize=8,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path


def warn_outside(scenario, ranges: sampler.Ranges | None = None) -> list[str]:
    """Warn (one line per field) where `scenario` lies outside the generalist's ranges."""
    problems = (ranges or sampler.load_ranges()).problems(scenario)
    for line in problems:
        warnings.warn(f"scenario '{scenario.name}' is outside the generalist's training ranges: {line}", stacklevel=2)
    return problems


def run_cli(args) -> int:
    if args.action == "sample":
        if not 1 <= args.count <= MAX_SAMPLES:
            raise ValueError(f"--count must lie in 1..{MAX_SAMPLES}, got {args.count}")
        ranges = sampler.load_ranges(args.ranges)
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out}: exists and is not a folder")
        written = []
        for s in sampler.sample_scenarios(args.count, args.seed, ranges):
            path = sampler.write_scenario(s, out / f"{s.name}.toml")
            if args.png:
                _draw(s, path.with_suffix(".png"))
            written.append(path)
        print(f"wrote {len(written)} scenarios to {out}/ (seed {args.seed}, ranges {ranges.source})")
        return 0
    scenario = load_scenario(args.file)
    if args.action == "show":
        default = Path(args.file).with_suffix(".png") if Path(args.file).suffix else Path(f"{args.file}.png")
        print(f"wrote {_draw(scenario, Path(args.out) if args.out else default)}")
        return 0
    problems = warn_outside(scenario, sampler.load_ranges(args.ranges))
    print(
        f"{scenario.name}: " + ("inside the ranges" if not problems else f"{len(problems)} field(s) outside the ranges")
    )
    return 0
