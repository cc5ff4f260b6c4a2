"""The paper's case starts as data, flights of one planner from given starts, and the failure-case finder.

Case starts (docs/model.md, "Metrics"; Yu, Sun & Sun 2022): Table 5 and Figures 10-17 give start positions
only. The paper prints no start headings, so every case here uses one documented rule:

    HEADING RULE: the start heading points at the target, phi0 = atan2(y_t - y0, x_t - x0),
    rounded to a whole degree (degrees counter-clockwise from the +x axis).

Rounding makes a case reproducible by hand: `parafoil-rl plan --scenario env1 --start 150 150
--heading 45` flies Fig. 10's case exactly. Every table and figure that shows a case states the
heading it used (`Case.heading_deg`).

A flight (`Flight`) is the row form of one trajectory that `plan`, the plots and the report
share: rows `t, x, y, z, heading, action`, where the action of a row is the one flown from that
row's state (NaN on the landing row), and the heading is in radians here (degrees in files).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from parafoil_rl.evaluation import plant_rollout, rollout
from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario

HEADING_RULE = "start heading toward the target, rounded to a whole degree (the paper gives none)"

# (x, y) starts; the paper's figure / table that shows each. The paper's text gives the first
# Table 5 start as (439, 299), its Table 5 and Fig. 18 caption as (434, 299); we use the caption.
TABLE5 = {
    "env1": [(434.0, 299.0), (72.0, 312.0), (339.0, 452.0)],
    "env2": [(432.0, 325.0), (165.0, 99.0)],
}
FIGURES = {
    "env1": [
        ("Fig. 10", (150.0, 150.0)),
        ("Fig. 11", (100.0, 400.0)),
        ("Fig. 12", (250.0, 250.0)),
        ("Fig. 13", (400.0, 130.0)),
    ],
    "env2": [
        ("Fig. 14", (198.0, 432.0)),
        ("Fig. 15", (115.0, 234.0)),
        ("Fig. 16", (232.0, 56.0)),
        ("Fig. 17", (338.0, 456.0)),
    ],
}


# Tables 3 and 4 (one training run, 100 tests): LR10, LR20, LR50, crash rate, mean landing error (m).
PAPER_TABLES = {
    "env1": {
        "ddpg": (0.01, 0.19, 0.63, 0.20, 33.8),
        "td3": (0.17, 0.74, 0.92, 0.13, 16.6),
        "itd3": (0.89, 0.92, 0.93, 0.05, 5.7),
    },
    "env2": {
        "ddpg": (0.05, 0.41, 0.60, 0.33, 37.7),
        "td3": (0.08, 0.48, 0.82, 0.15, 21.8),
        "itd3": (0.76, 0.91, 0.94, 0.04, 6.4),
    },
}

# Figs 23-24, env1: "all three algorithms fail" from (20, 180); "only improved TD3 succeeds" from (120, 440).
FAILURES = {"env1": [("Fig. 23", (20.0, 180.0)), ("Fig. 24", (120.0, 440.0))]}


@dataclass(frozen=True)
class Case:
    scenario: str
    source: str  # "Table 5" or "Fig. 10", ...
    x: float
    y: float
    heading_deg: float

    @property
    def start(self) -> tuple[float, float, float]:
        """(x, y, heading_rad), the form `rollout.fly` takes."""
        return (self.x, self.y, math.radians(self.heading_deg))

    @property
    def label(self) -> str:
        return f"{self.source}: ({self.x:g}, {self.y:g}), heading {self.heading_deg:g}°"

    @property
    def slug(self) -> str:
        src = self.source.lower().replace(". ", "").replace(" ", "")
        return f"{self.scenario}-{src}-{self.x:g}-{self.y:g}"


def heading_toward(x: float, y: float, target: Sequence[float]) -> float:
    """The case heading rule: degrees in [0, 360), toward `target`, rounded to a whole degree."""
    deg = math.degrees(math.atan2(target[1] - y, target[0] - x))
    return float(round(deg) % 360)


DRAWN_CASES = 4  # case starts drawn on a scenario the paper has none for


def drawn_cases(scenario: Scenario, n: int = DRAWN_CASES, seed: int = 0) -> list[Case]:
    """`n` case starts for a scenario the paper gives none for: random starts (the test start
    distribution, from `seed`), each heading toward the target as the paper's cases do."""
    import jax

    params = env.make_params(scenario)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    xs, ys, _ = (np.asarray(v) for v in jax.vmap(lambda k: env.sample_start(k, params))(keys))
    return [
        Case(scenario.name, f"drawn start {i + 1}", float(x), float(y), heading_toward(x, y, scenario.target))
        for i, (x, y) in enumerate(zip(xs, ys))
    ]


def paper_cases(scenario: Scenario, which: str = "all") -> list[Case]:
    """The paper's case starts for `scenario` (by its name: env1, env2; none for other names).

    which: "table5", "figures", "failures" (Figs 23-24) or "all" (figures, Table 5, then failures).
    """
    name = scenario.name
    out: list[Case] = []
    if which in ("figures", "all"):
        for src, (x, y) in FIGURES.get(name, []):
            out.append(Case(name, src, x, y, heading_toward(x, y, scenario.target)))
    if which in ("table5", "all"):
        for x, y in TABLE5.get(name, []):
            out.append(Case(name, "Table 5", x, y, heading_toward(x, y, scenario.target)))
    if which in ("failures", "all"):
        for src, (x, y) in FAILURES.get(name, []):
            out.append(Case(name, src, x, y, heading_toward(x, y, scenario.target)))
    if which not in ("figures", "table5", "failures", "all"):
        raise ValueError(f"which must be 'figures', 'table5', 'failures' or 'all', got {which!r}")
    return out


# ---------------------------------------------------------------------------------------------
# Flights


@dataclass
class Flight:
    """One trajectory as rows (numpy arrays of equal length n + 1 for n steps flown)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    heading: np.ndarray  # rad, [0, 2 pi)
    action: np.ndarray  # flown from each row's state; NaN on the last row
    outcome: str
    landing_point: tuple[float, float]
    landing_error: float  # m, NaN unless landed
    label: str = ""
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def start(self) -> tuple[float, float, float]:
        return (float(self.x[0]), float(self.y[0]), float(self.heading[0]))

    @property
    def landed(self) -> bool:
        return self.outcome == "landed"

    def rows(self) -> list[list[float]]:
        """[t, x, y, z, heading_deg, action] per row (heading in degrees, as in the files)."""
        deg = np.degrees(self.heading) % 360.0
        return [
            [
                float(self.t[i]),
                float(self.x[i]),
                float(self.y[i]),
                float(self.z[i]),
                float(deg[i]),
                float(self.action[i]),
            ]
            for i in range(len(self.t))
        ]

    @classmethod
    def from_rows(
        cls, rows, outcome: str, landing_point, landing_error, label: str = "", heading_unit: str = "rad", **extra
    ) -> Flight:
        a = np.asarray(rows, dtype=float).reshape(-1, 6)
        heading = np.radians(a[:, 4]) if heading_unit == "deg" else a[:, 4]
        return cls(
            a[:, 0],
            a[:, 1],
            a[:, 2],
            a[:, 3],
            np.mod(heading, 2 * np.pi),
            a[:, 5],
            outcome,
            (float(landing_point[0]), float(landing_point[1])),
            float("nan") if landing_error is None else float(landing_error),
            label,
            dict(extra),
        )


def flights_from_rollout(r: rollout.Rollout, label: str = "") -> list[Flight]:
    """Cut a (time-major) batch rollout into one `Flight` per start."""
    r = rollout.to_numpy(r)
    s = r.states
    out = []
    for i in range(r.outcome.shape[0]):
        n = int(r.alive[:, i].sum())
        action = np.full(n + 1, np.nan)
        action[:n] = r.actions[:n, i]
        code = int(r.outcome[i])
        out.append(
            Flight(
                t=s.time[: n + 1, i].astype(float),
                x=s.x[: n + 1, i].astype(float),
                y=s.y[: n + 1, i].astype(float),
                z=s.z[: n + 1, i].astype(float),
                heading=s.heading[: n + 1, i].astype(float),
                action=action,
                outcome=env.OUTCOMES[code],
                landing_point=(float(r.landing_point[i, 0]), float(r.landing_point[i, 1])),
                landing_error=float(r.landing_error[i]),
                label=label,
                extra={"overridden": np.asarray(r.overridden[:n, i], bool)} if r.overridden[:n, i].any() else {},
            )
        )
    return out


def fly_starts(
    policy_apply,
    policy_params,
    params: env.EnvParams,
    starts,
    label: str = "",
    shield: bool = False,
    disturbance_keys=None,
    plant: str = "4dof",
) -> list[Flight]:
    """Fly a policy (e.g. a `TrainedPlanner`'s apply/params) from (N, 3) starts (x, y, heading_rad)
    on `plant` ("4dof" or "6dof", plant_rollout.fly_on), through the safety shield with `shield`;
    under a disturbance, `disturbance_keys` (N, 2) draw it."""
    starts = np.asarray(starts, np.float32).reshape(-1, 3)
    r = plant_rollout.fly_on(plant, policy_apply, policy_params, params, starts, shield, disturbance_keys)
    return flights_from_rollout(r, label)


def fly_cases(planner, params: env.EnvParams, cases: Sequence[Case], label: str = "") -> list[Flight]:
    """Fly `planner` (anything with .apply and .params) from each case start, in one batch."""
    if not cases:
        return []
    return fly_starts(planner.apply, planner.params, params, [c.start for c in cases], label)


# ---------------------------------------------------------------------------------------------
# Failure cases (Figs 23-24)


@dataclass
class FailureCase:
    kind: str  # "avoidable crash", "crash" (avoidability unknown), "worst landing", or "none"
    index: int  # into the starts
    start: tuple[float, float, float]  # x, y, heading_rad
    outcome: str
    landing_error: float

    @property
    def heading_deg(self) -> float:
        return math.degrees(self.start[2]) % 360.0

    @property
    def label(self) -> str:
        err = "" if math.isnan(self.landing_error) else f", error {self.landing_error:.1f} m"
        return (
            f"{self.kind}: start ({self.start[0]:.0f}, {self.start[1]:.0f}), heading "
            f"{self.heading_deg:.0f}°, {self.outcome}{err}"
        )


def find_failure(outcome, landing_error, starts, unavoidable=None) -> FailureCase:
    """The failure case to show among flights from random `starts`.

    Preference: an avoidable crash (a crash from a start that `unavoidable` does not mark; the
    first one in the order of the starts), else, when no labels are given, any crash; else the
    landed flight with the largest landing error. Crashes from unavoidable starts are skipped:
    they show the scenario, not the planner.
    """
    outcome = np.asarray(outcome)
    err = np.asarray(landing_error, dtype=float)
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    crashed = (outcome != env.LANDED) & (outcome != env.FLYING)
    if unavoidable is not None:
        crashes = np.flatnonzero(crashed & ~np.asarray(unavoidable, bool))
        kind = "avoidable crash"
    else:
        crashes = np.flatnonzero(crashed)
        kind = "crash"
    if len(crashes):
        i = int(crashes[0])
    else:
        landed = np.flatnonzero(outcome == env.LANDED)
        if not len(landed):
            return FailureCase("none", -1, (math.nan,) * 3, "none", math.nan)
        i = int(landed[np.argmax(err[landed])])
        kind = "worst landing"
    return FailureCase(kind, i, tuple(float(v) for v in starts[i]), env.OUTCOMES[int(outcome[i])], float(err[i]))
