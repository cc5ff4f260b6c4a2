"""Optimal-control planner: the classical baseline (direct multiple shooting, CasADi + IPOPT).

Problem (same model and scenario files as the simulator)
    decision variables  a_0 .. a_{T-1} in [-1, 1], one per decision step (dt = 1 s, held
                        over the step, exactly as `env.step` flies it), and the shooting
                        nodes (x_k, y_k, phi_k), k = 1 .. T (plus the turn rate when the
                        scenario has an actuator lag: it is an affine recursion in the a's)
    step durations      h_k = clip(z_k / v_z, 0, dt): T = ceil(z0 / v_z / dt) steps, the last
                        one cut at landing like `env.step`; the flight time z0 / v_z is fixed
    dynamics            the exact arc of `model.arc_displacement`: chord v h sinc(theta / 2)
                        along phi + theta / 2, theta = (rate + yaw bias) h, plus wind drift w h.
                        sinc is a degree-24 Taylor polynomial (exact to 1e-13 for |theta| <= 2 pi,
                        smooth and branch-free at theta = 0)
    objective           |p_T - target|^2 + w_u sum_k (h_k/dt) (a_k^2 + (a_k - a_{k-1})^2),
                        a smooth (squared) version of r_u = 1 - |a| - |a_t - a_{t-1}|, with
                        a_{-1} the previous action (0 at the start of a flight). objective
                        "survive" keeps only the effort term: any crash-free flight.
    constraints         the no-fly zones and the area at every node AND at n_sub - 1 interior
                        points of each step (exact arc points; n_sub = 2 by default), with a
                        margin that covers what can happen between two checked points:
                        the chord between two points outside a circle of radius rho dips in at
                        most rho - sqrt(rho^2 - s^2/4), and the ground path leaves its chord by
                        at most R_g - sqrt(R_g^2 - s^2/4), with s the longest ground distance
                        between checked points ((v + |w|) dt / n_sub) and R_g = (v - |w|)^2 /
                        (v omega_max) the tightest ground-path radius of curvature in wind.
                        Zones get both terms, the (convex) area only the second, plus
                        `extra_margin` (5 cm) for float32 rounding in the simulator and its
                        8-chord crash check. env1: 0.17 m, env2: 0.41 m.

Public API
    plan(scenario, start, *, guess="geometric"|"policy"|array, policy_actions=None,
         altitude=None, prev_action=0., turn_rate=0., max_iter=300, ...) -> OCPResult
        `scenario`: a Scenario, a shipped name / TOML path, or EnvParams. `start` = (x, y,
        heading_rad). Raises OCPError (a ValueError) when the start is inside a zone or outside
        the area, and, unless raise_on_failure=False, "IPOPT did not converge: <status>".
    check(result, params, start) -> CheckResult
        flies result.actions in the simulator (`env.step` in a lax.scan) and returns the
        simulator's landing point, landing error and outcome: the numbers to report.
    fly_actions(params, start, actions, ...) -> dict of numpy arrays: the simulator flight.
    geometric_guess(...) -> actions: the loiter-near-the-target guidance guess.
    shifted(result, steps=1) -> (actions, warm): the plan and its multipliers shifted for a
        replan `steps` decisions later: plan(..., guess=actions, warm=warm, altitude=z, ...).
    plan_robust(scenario, start, *, tries=ROBUST_TRIES, raise_on_failure=True, **plan_kwargs)
        -> OCPResult: `plan` from each try in turn until one converges (a converged plan that
        IPOPT only calls acceptable must also land in the simulator). The default recipe: the
        geometric guess; a restart from its last iterate (300 more iterations); the other loiter
        direction and its restart; the margin tapered in over the first 10 steps (a start closer
        than the margin to an edge or a zone) and its restart. `result.tries` lists every solve;
        when none converges the status is FAILED_STATUS ("Not_Converged") and OCPError is raised
        unless raise_on_failure=False. The MPC's first plan (planners/mpc.py) uses it.
    plan_cli_result(scenario, start, *, guess="geometric", policy_actions=None,
                    max_iter=300, fallback=True) -> dict
        for `parafoil-rl plan --model ocp`: keys planner, scenario, start, landing_point
        [x, y], landing_error_m, outcome ("landed", "no_fly_zone", "out_of_area"),
        plan_time_s (guess + solve, solver build included on the first call), solve_time_s,
        cpu_time_s (process CPU time of guess + solve), build_time_s, solver_status,
        iterations, guess, predicted_landing_error_m, and trajectory: list of rows (t, x, y, z, heading, action) of the SIMULATOR flight (the
        action of a row is the one flown from that row's state; NaN on the landing row).
        With fallback=True the plan is `plan_robust`'s (`guess` first, then ROBUST_TRIES);
        OCPError is raised when every try fails.

Solvers are cached per (scenario constants, T, options): the first plan for a scenario pays
the symbolic build (reported as build_time_s), later plans only the IPOPT solve.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from parafoil_rl.sim import env
from parafoil_rl.sim.scenario import Scenario, load_scenario

__all__ = [
    "OCPError",
    "OCPResult",
    "CheckResult",
    "plan",
    "plan_robust",
    "ROBUST_TRIES",
    "FAILED_STATUS",
    "turn_guess",
    "taper_margins",
    "check",
    "fly_actions",
    "geometric_guess",
    "plan_cli_result",
    "problem_for",
    "shifted",
]

SUCCESS_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


class OCPError(ValueError):
    """The start is infeasible (inside a zone, outside the area) or the solver failed."""


# ---------------------------------------------------------------------------------------------
# Problem data (concrete floats from EnvParams)


@dataclass(frozen=True)
class Problem:
    airspeed: float
    sink_rate: float
    max_turn_rate: float
    yaw_rate_bias: float
    actuator_lag: float
    dt: float
    area: tuple[float, float, float, float]
    target: tuple[float, float]
    wind: tuple[float, float]
    zones: tuple[tuple[float, float, float], ...]
    altitude: float

    def n_steps(self, z: float) -> int:
        return max(1, int(math.ceil(z / self.sink_rate / self.dt - 1e-6)))

    def durations(self, z: float) -> np.ndarray:
        n = self.n_steps(z)
        zk = z - self.sink_rate * self.dt * np.arange(n)
        return np.clip(zk / self.sink_rate, 0.0, self.dt)

    def margins(self, n_sub: int, extra: float) -> tuple[float, float]:
        """(zone margin, area margin) in metres; see the module docstring."""
        w = math.hypot(*self.wind)
        s = (self.airspeed + w) * self.dt / n_sub
        omega = self.max_turn_rate + abs(self.yaw_rate_bias)
        r_g = (self.airspeed - w) ** 2 / (self.airspeed * omega) if omega > 0 else math.inf
        bulge = r_g - math.sqrt(max(r_g**2 - s**2 / 4, 0.0)) if s / 2 < r_g else s / 2
        r_min = min((z[2] for z in self.zones), default=math.inf)
        dip = r_min - math.sqrt(r_min**2 - s**2 / 4) if s / 2 < r_min else s / 2
        return bulge + dip + extra, bulge + extra


MAX_OCP_ZONES = 10  # docs/reliability.md: 20 zones took minutes without converging


def problem_for(scenario: Scenario | env.EnvParams | str | Path) -> tuple[Problem, env.EnvParams]:
    params = (
        scenario
        if isinstance(scenario, env.EnvParams)
        else env.make_params(scenario if isinstance(scenario, Scenario) else load_scenario(scenario))
    )
    v = params.vehicle
    zones = tuple((float(z[0]), float(z[1]), float(z[2])) for z in np.asarray(params.zones) if z[2] > 0)
    if len(zones) > MAX_OCP_ZONES:
        raise ValueError(
            f"the OCP planner handles at most {MAX_OCP_ZONES} no-fly zones (its constraints grow with steps x zones), "
            f"this scenario has {len(zones)}; use the learned planner"
        )
    prob = Problem(
        airspeed=float(v.airspeed),
        sink_rate=float(v.sink_rate),
        max_turn_rate=float(v.max_turn_rate),
        yaw_rate_bias=float(v.yaw_rate_bias),
        actuator_lag=float(v.actuator_lag),
        dt=float(v.dt),
        area=tuple(float(a) for a in np.asarray(params.area)),
        target=tuple(float(t) for t in np.asarray(params.target)),
        wind=tuple(float(w) for w in np.asarray(params.wind)),
        zones=zones,
        altitude=float(params.altitude),
    )
    if (prob.max_turn_rate + abs(prob.yaw_rate_bias)) * prob.dt > 2 * math.pi:
        raise OCPError("turn per step exceeds 2 pi: the sinc polynomial of the OCP is not valid there")
    return prob, params


def _check_start(prob: Problem, x: float, y: float) -> None:
    a = prob.area
    if not (a[0] <= x <= a[1] and a[2] <= y <= a[3]):
        raise OCPError(
            f"infeasible start: ({x:.1f}, {y:.1f}) lies outside the area "
            f"x in [{a[0]:g}, {a[1]:g}], y in [{a[2]:g}, {a[3]:g}]"
        )
    for i, (zx, zy, zr) in enumerate(prob.zones):
        if math.hypot(x - zx, y - zy) < zr:
            raise OCPError(
                f"infeasible start: ({x:.1f}, {y:.1f}) lies inside no-fly zone {i} "
                f"(centre ({zx:g}, {zy:g}), radius {zr:g} m)"
            )


# ---------------------------------------------------------------------------------------------
# The model in float64 numpy (guesses, predicted paths) and in CasADi (the NLP)

_SINC_COEF = [(-1) ** n / math.factorial(2 * n + 1) for n in range(13)]  # sinc(t) = sum c_n t^(2n)


def _sinc(t):
    u = t * t
    acc = _SINC_COEF[-1]
    for c in reversed(_SINC_COEF[:-1]):
        acc = acc * u + c
    return acc


def _arc(x, y, phi, rate, h, prob: Problem, cos, sin, wind=None):
    wx, wy = prob.wind if wind is None else wind  # the NLP passes its wind parameter
    theta = (rate + prob.yaw_rate_bias) * h
    chord = prob.airspeed * h * _sinc(0.5 * theta)
    mid = phi + 0.5 * theta
    return (x + chord * cos(mid) + wx * h, y + chord * sin(mid) + wy * h, phi + theta)


def _lag_alpha(prob: Problem, h, exp):
    return 1.0 if prob.actuator_lag <= 0 else 1.0 - exp(-h / prob.actuator_lag)


def _predict(prob: Problem, x, y, phi, rate0, actions, h) -> np.ndarray:
    """(T + 1, 3) nodes x, y, phi (unwrapped) for the actions, in float64."""
    out = np.empty((len(h) + 1, 3))
    out[0] = (x, y, phi)
    rate = rate0
    for k, (a, hk) in enumerate(zip(actions, h)):
        cmd = float(np.clip(a, -1, 1)) * prob.max_turn_rate
        rate = rate + _lag_alpha(prob, hk, math.exp) * (cmd - rate)
        x, y, phi = _arc(x, y, phi, rate, hk, prob, math.cos, math.sin)
        out[k + 1] = (x, y, phi)
    return out


def _clearance(prob: Problem, px, py) -> float:
    """Smallest distance to a zone edge or the area edge (negative inside a zone / outside)."""
    a = prob.area
    c = min(px - a[0], a[1] - px, py - a[2], a[3] - py)
    for zx, zy, zr in prob.zones:
        c = min(c, math.hypot(px - zx, py - zy) - zr)
    return c


def geometric_guess(
    prob: Problem,
    x: float,
    y: float,
    phi: float,
    z: float,
    direction: float = 1.0,
    rate0: float = 0.0,
    lookahead: int = 6,
    clearance: float = 12.0,
) -> np.ndarray:
    """Guidance-law guess: home on the target, burn spare altitude in full-rate circles
    (`direction` +1 left / -1 right) once within ~3 turn radii, and turn away from a zone or
    the area edge seen within `lookahead` steps. Ends near the target, typically with less
    than one circle of spare glide distance left for the optimiser to absorb."""
    h = prob.durations(z)
    n = len(h)
    radius = prob.airspeed / prob.max_turn_rate
    circle = 2 * math.pi * radius
    tx, ty = prob.target
    actions = np.zeros(n)
    rate = rate0

    def ahead(xs, ys, ps, r, a, k0):
        worst = math.inf
        for j in range(k0, min(n, k0 + lookahead)):
            cmd = a * prob.max_turn_rate
            r = r + _lag_alpha(prob, h[j], math.exp) * (cmd - r)
            xs, ys, ps = _arc(xs, ys, ps, r, h[j], prob, math.cos, math.sin)
            worst = min(worst, _clearance(prob, xs, ys))
        return worst

    for k in range(n):
        t_rem = float(h[k:].sum())
        dx, dy = tx - x, ty - y
        dist = math.hypot(dx, dy)
        ux, uy = (dx / dist, dy / dist) if dist > 1e-9 else (0.0, 0.0)
        ground = prob.airspeed + prob.wind[0] * ux + prob.wind[1] * uy
        spare = ground * t_rem - dist
        err = math.atan2(math.sin(math.atan2(dy, dx) - phi), math.cos(math.atan2(dy, dx) - phi))
        if spare > 1.1 * circle and dist < 3 * radius:
            a = direction
        else:
            a = float(np.clip(1.5 * err / (prob.max_turn_rate * prob.dt), -1, 1))
        if ahead(x, y, phi, rate, a, k) < clearance:
            options = [a, direction, -direction, 0.0, 0.5 * direction, -0.5 * direction]
            a = max(options, key=lambda o: ahead(x, y, phi, rate, o, k))
        actions[k] = a
        cmd = a * prob.max_turn_rate
        rate = rate + _lag_alpha(prob, h[k], math.exp) * (cmd - rate)
        x, y, phi = _arc(x, y, phi, rate, h[k], prob, math.cos, math.sin)
    return actions


def turn_guess(
    prob: Problem, x: float, y: float, phi: float, z: float, direction: float, steps: int, rate0: float = 0.0
) -> np.ndarray:
    """`steps` decisions of a full-rate turn (`direction` +1 left / -1 right), then the geometric
    guess from where the turn ends: the escape manoeuvre of a start that points at an edge or a
    zone (the shield's turn-then-straight family, evaluation/shield.py, in the OCP's own model)."""
    h = prob.durations(z)
    k = min(max(int(steps), 0), len(h))
    head = np.full(k, float(direction))
    if k == len(h):
        return head
    nodes = _predict(prob, x, y, phi, rate0, head, h[:k])
    rate = rate0
    for hk in h[:k]:
        rate = rate + _lag_alpha(prob, hk, math.exp) * (direction * prob.max_turn_rate - rate)
    xk, yk, pk = nodes[-1]
    tail = geometric_guess(prob, xk, yk, pk, z - prob.sink_rate * float(h[:k].sum()), direction, rate)
    return np.concatenate([head, tail])[: len(h)]


def _guess_score(prob: Problem, nodes: np.ndarray) -> float:
    crash = sum(max(0.0, -_clearance(prob, px, py)) for px, py in nodes[:, :2])
    return math.hypot(nodes[-1, 0] - prob.target[0], nodes[-1, 1] - prob.target[1]) + 100.0 * crash


# ---------------------------------------------------------------------------------------------
# The NLP, built once per (problem, T, options)

# Least recently used first. Bounded: an MPC flight builds a solver for each horizon it replans
# with, and a study over many scenarios kept every one (a benchmark process held 23 GB after 100
# MPC flights over 20 scenarios).
_SOLVERS: OrderedDict[Any, dict[str, Any]] = OrderedDict()
MAX_SOLVERS = 160
N_FIXED_P = 7  # NLP parameters before the step durations: x0, y0, phi0, prev_action, rate0, wind_x, wind_y


def _solver_key(prob: Problem) -> Problem:
    """The part of a problem that shapes the NLP: the wind, the sink rate and the altitude are
    parameters (the wind in p, the others through the step durations), so a replan with a new
    wind estimate reuses the solver (model-predictive control, planners/mpc.py)."""
    return dataclasses.replace(prob, wind=(0.0, 0.0), sink_rate=1.0, altitude=1.0)


def _bounds(prob: Problem, n: int, n_sub: int, extra_margin, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """(lbg, ubg) of the NLP's constraints, in `_build`'s order; the margins depend on the wind.
    `extra_margin`: one float, or one per step (the margin taper of `plan_robust`)."""
    if np.ndim(extra_margin) == 0:
        lb, ub = _step_bounds(prob, n_sub, float(extra_margin), nx)
        return np.tile(lb, n), np.tile(ub, n)
    blocks = [_step_bounds(prob, n_sub, float(m), nx) for m in np.broadcast_to(extra_margin, (n,))]
    return np.concatenate([b[0] for b in blocks]), np.concatenate([b[1] for b in blocks])


def _step_bounds(prob: Problem, n_sub: int, extra_margin: float, nx: int) -> tuple[np.ndarray, np.ndarray]:
    """The bounds of one step's block of constraints: the dynamics, then the checked points."""
    zone_margin, area_margin = prob.margins(n_sub, extra_margin)
    ax0, ax1, ay0, ay1 = prob.area
    lb, ub = [0.0] * nx, [0.0] * nx
    for _ in range(n_sub):  # n_sub - 1 interior points and the node
        for _zx, _zy, zr in prob.zones:
            lb.append((zr + zone_margin) ** 2)
            ub.append(math.inf)
        lb += [ax0 + area_margin, ay0 + area_margin]
        ub += [ax1 - area_margin, ay1 - area_margin]
    return np.array(lb, float), np.array(ub, float)


def _build(
    prob: Problem,
    n: int,
    n_sub: int,
    extra_margin: float,
    effort_weight: float,
    objective: str,
    max_iter: int,
    tol: float,
    warm_start: bool = False,
) -> dict[str, Any]:
    import casadi as ca

    key = (prob, n, n_sub, extra_margin, effort_weight, objective, max_iter, tol, warm_start)
    if key in _SOLVERS:
        _SOLVERS.move_to_end(key)
        return _SOLVERS[key]
    t0 = time.perf_counter()
    lag = prob.actuator_lag > 0
    nx = 4 if lag else 3
    A = ca.SX.sym("a", n)
    X = ca.SX.sym("X", nx, n)  # nodes 1..n
    P = ca.SX.sym("p", N_FIXED_P + n)  # x0, y0, phi0, prev_action, rate0, wind_x, wind_y, h_0..h_{n-1}
    h = P[N_FIXED_P:]
    wind = (P[5], P[6])

    g = []
    cost_u = 0
    prev = ca.vertcat(P[0], P[1], P[2])
    rate_prev = P[4]
    a_prev = P[3]
    for k in range(n):
        cmd = A[k] * prob.max_turn_rate
        rate = rate_prev + (1 - ca.exp(-h[k] / prob.actuator_lag)) * (cmd - rate_prev) if lag else cmd
        x, y, phi = prev[0], prev[1], prev[2]
        nxt = _arc(x, y, phi, rate, h[k], prob, ca.cos, ca.sin, wind)
        g.append(X[0:3, k] - ca.vertcat(*nxt))
        if lag:
            g.append(X[3, k] - rate)
        # checked points: interior sub-points of step k (from the exact arc) and node k+1;
        # their bounds (with the wind-dependent margins) come from `_bounds`, in this order
        pts = [_arc(x, y, phi, rate, h[k] * j / n_sub, prob, ca.cos, ca.sin, wind)[:2] for j in range(1, n_sub)]
        pts.append((X[0, k], X[1, k]))
        for px, py in pts:
            for zx, zy, _zr in prob.zones:
                g.append((px - zx) ** 2 + (py - zy) ** 2)
            g.append(ca.vertcat(px, py))
        cost_u = cost_u + (h[k] / prob.dt) * (A[k] ** 2 + (A[k] - a_prev) ** 2)
        a_prev = A[k]
        prev = X[0:3, k]
        rate_prev = X[3, k] if lag else rate
    ex, ey = X[0, n - 1] - prob.target[0], X[1, n - 1] - prob.target[1]
    landing = ex**2 + ey**2
    J = effort_weight * cost_u + (landing if objective == "landing" else 0)

    w = ca.vertcat(A, ca.vec(X))
    nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}
    opts = {
        "print_time": False,
        "ipopt": {
            "print_level": 0,
            "max_iter": max_iter,
            "tol": tol,
            "acceptable_tol": 1e-4,
            "acceptable_iter": 10,
            "sb": "yes",
            "mu_strategy": "adaptive",
        },
    }
    if warm_start:  # primal-dual warm start from a shifted earlier solution (replanning)
        opts["ipopt"].update(
            {
                "warm_start_init_point": "yes",
                "warm_start_bound_push": 1e-6,
                "warm_start_slack_bound_push": 1e-6,
                "warm_start_mult_bound_push": 1e-6,
                "mu_init": 1e-4,
            }
        )
    solver = ca.nlpsol("ocp", "ipopt", nlp, opts)
    lbw = np.concatenate([-np.ones(n), np.full(nx * n, -np.inf)])
    ubw = np.concatenate([np.ones(n), np.full(nx * n, np.inf)])
    entry = {
        "solver": solver,
        "lbw": lbw,
        "ubw": ubw,
        "nx": nx,
        "build_time_s": time.perf_counter() - t0,
        "landing": ca.Function("landing", [w, P], [ca.sqrt(landing)]),
        "block": (nx + n_sub * (len(prob.zones) + 2)),
    }  # constraints per step
    _SOLVERS[key] = entry
    while len(_SOLVERS) > MAX_SOLVERS:
        _SOLVERS.popitem(last=False)
    return entry


# ---------------------------------------------------------------------------------------------
# Planning


@dataclass
class OCPResult:
    actions: np.ndarray  # (T,) actions for the T decision steps, the last cut at landing
    path: np.ndarray  # (T + 1, 4) predicted x, y, z, heading (unwrapped) at the nodes
    success: bool
    status: str  # IPOPT return status
    iterations: int
    solve_time_s: float  # guess + IPOPT wall time
    cpu_time_s: float  # the same in process CPU time (robust to other jobs on a shared machine)
    build_time_s: float  # symbolic build paid by this call (0 when the solver was cached)
    objective: float
    predicted_landing_error: float  # m, from the OCP's own (float64) model
    guess: str
    start: tuple[float, float, float]
    durations: np.ndarray = field(repr=False, default=None)
    multipliers: dict | None = field(repr=False, default=None)
    tries: list | None = field(repr=False, default=None)  # plan_robust: one dict per solve it made


def _resolve_guess(prob, guess, policy_actions, x, y, phi, z, rate0, n) -> tuple[str, np.ndarray]:
    h = prob.durations(z)
    if isinstance(guess, str):
        if guess in ("geometric", "geometric~"):  # the better of the two directions; ~: the other one
            cands = {
                f"geometric{'+' if d > 0 else '-'}": geometric_guess(prob, x, y, phi, z, d, rate0) for d in (1.0, -1.0)
            }
            ranked = sorted(cands, key=lambda c: _guess_score(prob, _predict(prob, x, y, phi, rate0, cands[c], h)))
            name = ranked[guess == "geometric~"]
            return name, cands[name]
        if guess in ("geometric+", "geometric-"):
            return guess, geometric_guess(prob, x, y, phi, z, 1.0 if guess[-1] == "+" else -1.0, rate0)
        if guess == "policy":
            if policy_actions is None:
                raise OCPError("guess='policy' needs policy_actions (the actions of a policy rollout)")
            guess, name = policy_actions, "policy"
        elif guess == "straight":
            return "straight", np.zeros(n)
        elif guess.startswith("turn") and guess[4:5] in "+-" and guess[5:].isdigit():
            return guess, turn_guess(prob, x, y, phi, z, 1.0 if guess[4] == "+" else -1.0, int(guess[5:]), rate0)
        else:
            raise OCPError(
                f"unknown guess '{guess}' (geometric, geometric~, geometric+, geometric-, policy, straight, turn+K, turn-K, "
                "or an array)"
            )
    else:
        name = "array"
    arr = np.clip(np.asarray(guess, float).reshape(-1), -1, 1)
    arr = np.nan_to_num(arr)
    if len(arr) < n:  # a rollout that crashed early: hold the last action
        arr = np.concatenate([arr, np.full(n - len(arr), arr[-1] if len(arr) else 0.0)])
    return name, arr[:n]


def _setup(scenario, start, altitude):
    prob, params = problem_for(scenario)
    x, y, phi = (float(s) for s in start)
    z = prob.altitude if altitude is None else float(altitude)
    if z <= 0:
        raise OCPError(f"altitude must be > 0, got {z}")
    _check_start(prob, x, y)
    return prob, params, x, y, phi, z


def _initial_point(prob: Problem, nx: int, a0, nodes, h, turn_rate: float) -> np.ndarray:
    """The NLP's primal start: the actions, then the nodes (and turn rates) they fly through."""
    if nx == 4:
        rates = np.empty(len(h))
        r = turn_rate
        for k in range(len(h)):
            r = r + _lag_alpha(prob, h[k], math.exp) * (a0[k] * prob.max_turn_rate - r)
            rates[k] = r
        X0 = np.vstack([nodes[1:].T, rates])
    else:
        X0 = nodes[1:].T
    return np.concatenate([a0, X0.reshape(-1, order="F")])


def plan(
    scenario,
    start: Sequence[float],
    *,
    guess: str | np.ndarray = "geometric",
    policy_actions=None,
    altitude: float | None = None,
    prev_action: float = 0.0,
    turn_rate: float = 0.0,
    max_iter: int = 300,
    effort_weight: float = 0.1,
    n_sub: int = 2,
    extra_margin: float = 0.05,
    objective: str = "landing",
    tol: float = 1e-6,
    warm: dict | None = None,
    raise_on_failure: bool = True,
    bounds_margin: float | None = None,
) -> OCPResult:
    """Plan a flight from `start` = (x, y, heading_rad) at `altitude` (default: the scenario's).

    `guess`: "geometric" (the better of the left/right loiter guidance guesses), "geometric+",
    "geometric-", "policy" (uses `policy_actions`, e.g. a learned policy's rollout actions),
    "straight", "turn+K" / "turn-K" (K steps of a full-rate left / right turn, then the
    geometric guess), or an action array (warm start: e.g. the previous plan shifted by one step).
    `warm`: multipliers for this problem size (see `shifted`): IPOPT then starts from the
    primal-dual point (warm_start_init_point), the cheap way to replan every second.
    `prev_action` / `turn_rate` carry a flight in progress (replanning).
    `bounds_margin`: solve with this extra margin in the constraint bounds instead of
    `extra_margin` (same solver: the margin homotopy of `plan_robust` solves at a smaller one first).
    """
    if objective not in ("landing", "survive"):
        raise OCPError(f"unknown objective '{objective}' (landing or survive)")
    prob, _, x, y, phi, z = _setup(scenario, start, altitude)
    h = prob.durations(z)
    n = len(h)
    t_guess, c_guess = time.perf_counter(), time.process_time()
    name, a0 = _resolve_guess(prob, guess, policy_actions, x, y, phi, z, turn_rate, n)
    nodes = _predict(prob, x, y, phi, turn_rate, a0, h)
    guess_time, guess_cpu = time.perf_counter() - t_guess, time.process_time() - c_guess

    use_warm = warm is not None and len(warm.get("lam_x", [])) == (1 + (4 if prob.actuator_lag > 0 else 3)) * n
    key = (_solver_key(prob), n, n_sub, extra_margin, effort_weight, objective, max_iter, tol, use_warm)
    cached = key in _SOLVERS
    s = _build(*key)
    w0 = _initial_point(prob, s["nx"], a0, nodes, h, turn_rate)
    p = np.concatenate([[x, y, phi, prev_action, turn_rate, *prob.wind], h])
    lbg, ubg = _bounds(prob, n, n_sub, extra_margin if bounds_margin is None else bounds_margin, s["nx"])
    kwargs = dict(x0=w0, p=p, lbx=s["lbw"], ubx=s["ubw"], lbg=lbg, ubg=ubg)
    if use_warm and len(warm.get("lam_g", [])) == len(lbg):
        kwargs.update(lam_g0=warm["lam_g"], lam_x0=warm["lam_x"])
    t0, c0 = time.perf_counter(), time.process_time()
    sol = s["solver"](**kwargs)
    solve_time, solve_cpu = time.perf_counter() - t0, time.process_time() - c0
    st = s["solver"].stats()
    status = str(st.get("return_status", "unknown"))
    result = _result(prob, sol, st, (x, y, phi, z), turn_rate, h, name)
    result.solve_time_s, result.cpu_time_s = solve_time + guess_time, solve_cpu + guess_cpu
    result.build_time_s = 0.0 if cached else s["build_time_s"]
    if raise_on_failure and not result.success:
        raise OCPError(
            f"IPOPT did not converge: {status} (after {result.iterations} iterations, "
            f"guess '{name}', start ({x:.1f}, {y:.1f}, {phi:.3f} rad))"
        )
    return result


def _result(prob: Problem, sol, st: dict, start4, turn_rate: float, h, name: str) -> OCPResult:
    """The OCPResult of one IPOPT solve (times filled in by the caller)."""
    x, y, phi, z = start4
    n = len(h)
    status = str(st.get("return_status", "unknown"))
    wopt = np.asarray(sol["x"]).reshape(-1)
    actions = np.clip(wopt[:n], -1, 1)
    pred = _predict(prob, x, y, phi, turn_rate, actions, h)
    zs = np.concatenate([[z], np.maximum(z - prob.sink_rate * np.cumsum(h), 0.0)])
    return OCPResult(
        actions=actions,
        path=np.column_stack([pred[:, :2], zs, pred[:, 2]]),
        success=bool(st.get("success", False)) or status in SUCCESS_STATUSES,
        status=status,
        iterations=int(st.get("iter_count", -1)),
        solve_time_s=0.0,
        cpu_time_s=0.0,
        build_time_s=0.0,
        objective=float(sol["f"]),
        predicted_landing_error=float(math.hypot(pred[-1, 0] - prob.target[0], pred[-1, 1] - prob.target[1])),
        guess=name,
        start=(x, y, phi),
        durations=h,
        multipliers={"lam_g": np.asarray(sol["lam_g"]).reshape(-1), "lam_x": np.asarray(sol["lam_x"]).reshape(-1)},
    )


def shifted(result: OCPResult, steps: int = 1) -> tuple[np.ndarray, dict | None]:
    """(actions, warm) to replan `steps` decisions later from `result`: the plan and its
    multipliers with the first steps dropped, for `plan(..., guess=actions, warm=warm)`."""
    n = len(result.actions)
    if n - steps < 1:
        return result.actions[-1:], None
    m = result.multipliers
    nx = (len(m["lam_x"]) - n) // n
    block = len(m["lam_g"]) // n
    lam_x = np.concatenate([m["lam_x"][steps:n], m["lam_x"][n + nx * steps :]])
    return result.actions[steps:], {"lam_g": m["lam_g"][block * steps :], "lam_x": lam_x}


# ---------------------------------------------------------------------------------------------
# Flying a plan in the simulator


def _fly_scan():
    import jax
    import jax.numpy as jnp

    @jax.jit
    def run(params, state, actions):
        def body(st, a):
            _, nxt, _, _, _ = env.step(None, st, a, params)
            return nxt, nxt

        _, traj = jax.lax.scan(body, state, actions)
        return jax.tree_util.tree_map(lambda s0, s: jnp.concatenate([s0[None], s]), state, traj)

    return run


_FLY = None


def fly_actions(
    params: env.EnvParams,
    start,
    actions,
    *,
    altitude: float | None = None,
    prev_action: float = 0.0,
    turn_rate: float = 0.0,
    time0: float = 0.0,
) -> dict:
    """Fly an action sequence in the simulator (`env.step`, float32) from `start` = (x, y, heading).

    Returns numpy arrays t, x, y, z, heading, action (per state; the action flown from it, NaN
    after the end), outcome (str), landing_point, landing_error, n_flown. Steps beyond the
    given actions hold the last action (a plan covers the whole flight, so normally none)."""
    import jax.numpy as jnp

    global _FLY
    if _FLY is None:
        _FLY = _fly_scan()
    state = env.state_at(start[0], start[1], start[2], params)
    f = jnp.float32
    state = state._replace(prev_action=f(prev_action), turn_rate=f(turn_rate), time=f(time0))
    if altitude is not None:
        state = state._replace(z=f(altitude))
    z = float(state.z)
    n = max(1, int(math.ceil(z / float(params.vehicle.sink_rate) / float(params.vehicle.dt) - 1e-6)))
    acts = np.asarray(actions, np.float32).reshape(-1)[:n]
    if len(acts) < n:
        acts = np.concatenate([acts, np.full(n - len(acts), acts[-1] if len(acts) else 0.0, np.float32)])
    traj = {k: np.asarray(v) for k, v in _FLY(params, state, jnp.asarray(acts))._asdict().items()}
    done = traj["done"]
    end = int(np.argmax(done)) if done.any() else len(done) - 1
    flown = np.full(len(done), np.nan)
    flown[:end] = np.clip(acts[:end], -1, 1)
    code = int(traj["outcome"][end])
    return {
        "t": traj["time"][: end + 1],
        "x": traj["x"][: end + 1],
        "y": traj["y"][: end + 1],
        "z": traj["z"][: end + 1],
        "heading": traj["heading"][: end + 1],
        "action": flown[: end + 1],
        "outcome": env.OUTCOMES[code],
        "landing_point": (float(traj["x"][end]), float(traj["y"][end])),
        "landing_error": float(traj["landing_error"][end]),
        "n_flown": end,
    }


@dataclass
class CheckResult:
    landing_point: tuple[float, float]
    landing_error: float  # m, NaN unless landed
    outcome: str
    flight: dict  # fly_actions output

    @property
    def landed(self) -> bool:
        return self.outcome == "landed"


def check(result: OCPResult, params, start=None, **kwargs) -> CheckResult:
    """Fly `result.actions` in the simulator; its landing error is the one to report."""
    if not isinstance(params, env.EnvParams):
        params = problem_for(params)[1]
    flight = fly_actions(params, result.start if start is None else start, result.actions, **kwargs)
    return CheckResult(flight["landing_point"], flight["landing_error"], flight["outcome"], flight)


# ---------------------------------------------------------------------------------------------
# Several tries: the recipe that converges on (almost) every avoidable start

FAILED_STATUS = "Not_Converged"  # plan_robust's status when no try converged
HOMOTOPY_MARGIN = 0.05  # m: the homotopy's first solve uses the exact (no extra) margin
TAPER_STEPS = 10  # steps over which a 'taper:' try's margin rises to the full one
# plan_robust's default recipe (docs/generalist.md, "The OCP on the held-out starts", measures it;
# benchmarks/ocp_convergence.py): the geometric guess; where IPOPT runs out of iterations, 300 more
# from its last iterate; the other loiter direction, again with a restart; and where the start lies
# closer to a zone or an edge than the margin (the full margin is infeasible from the first step),
# the margin tapered in over the first TAPER_STEPS steps.
ROBUST_TRIES = ("geometric", "restart", "geometric~", "restart", "taper:geometric", "taper:restart")


def _parse_try(attempt: str, max_iter: int) -> tuple[str, str, int]:
    """(guess, mode, max_iter) of a try '[homotopy:|taper:]GUESS[@ITER]' (mode '' without a prefix)."""
    mode, _, rest = attempt.partition(":") if attempt.startswith(("homotopy:", "taper:")) else ("", "", attempt)
    guess, _, it = rest.partition("@")
    return guess, mode, int(it) if it else max_iter


def taper_margins(n: int, extra_margin: float, steps: int = TAPER_STEPS) -> np.ndarray:
    """Per-step extra margins rising linearly from HOMOTOPY_MARGIN at the first step to
    `extra_margin` after `steps` steps: a start closer than the margin to a zone or an edge
    (the full margin is then infeasible from the first step) keeps the full margin downstream."""
    ramp = HOMOTOPY_MARGIN + (extra_margin - HOMOTOPY_MARGIN) * np.arange(n) / max(steps, 1)
    return np.minimum(ramp, extra_margin)


def _one_try(attempt: str, params, start, last: OCPResult | None, kw: dict) -> OCPResult | None:
    """One try of `plan_robust`: None when it does not apply (a restart with nothing to restart)."""
    guess, mode, max_iter = _parse_try(attempt, kw.pop("max_iter", 300))
    kw = {**kw, "max_iter": max_iter, "raise_on_failure": False}
    if mode == "taper":
        prob = problem_for(params)[0]
        n = prob.n_steps(prob.altitude if kw.get("altitude") is None else kw["altitude"])
        kw["bounds_margin"] = taper_margins(n, kw.get("extra_margin", 0.05))
    cpu, build = 0.0, 0.0
    if guess == "restart":  # more iterations: go on from where the previous try stopped
        if last is None or last.success:
            return None
        guess = last.actions
    elif guess == "guidance":
        from parafoil_rl.planners.guidance import guidance_actions

        c0 = time.process_time()
        guess = guidance_actions(
            params,
            start,
            altitude=kw.get("altitude"),
            prev_action=kw.get("prev_action", 0.0),
            turn_rate=kw.get("turn_rate", 0.0),
        )
        cpu = time.process_time() - c0
    if mode == "homotopy":  # the same problem with the exact margin first, then the full one from its solution
        first = plan(params, start, guess=guess, bounds_margin=HOMOTOPY_MARGIN, **kw)
        cpu, build, guess = cpu + first.cpu_time_s, build + first.build_time_s, first.actions
    res = plan(params, start, guess=guess, **kw)
    res.cpu_time_s, res.build_time_s = res.cpu_time_s + cpu, res.build_time_s + build
    if mode or "@" in attempt or isinstance(guess, np.ndarray):  # a plain guess keeps its resolved name
        res.guess = attempt
    return res


def _flies(res: OCPResult, params, kw: dict) -> bool:
    """A converged plan that IPOPT called only acceptable is kept if the simulator lands it."""
    if res.status == "Solve_Succeeded":
        return True
    fl = fly_actions(
        params,
        res.start,
        res.actions,
        altitude=kw.get("altitude"),
        prev_action=kw.get("prev_action", 0.0),
        turn_rate=kw.get("turn_rate", 0.0),
    )
    return fl["outcome"] == "landed"


def plan_robust(
    scenario,
    start: Sequence[float],
    *,
    tries: Sequence[str] = ROBUST_TRIES,
    raise_on_failure: bool = True,
    **plan_kwargs,
) -> OCPResult:
    """`plan` from each try in turn until one converges (and, if only to IPOPT's acceptable
    level, lands in the simulator). A try is 'GUESS' (any `plan` guess, 'guidance': the guidance
    law flown in the simulator, 'restart': on from the previous try's last iterate),
    optionally 'homotopy:GUESS' (solve with the exact margin first, then the full
    `extra_margin` from that solution) and '@ITER' (another iteration limit).

    The result is the first converged try's, with `guess` its attempt, cpu / build times summed over
    all tries and `tries` listing each (attempt, status, iterations, cpu_s). When none converges its
    status is FAILED_STATUS (success False) and, unless raise_on_failure=False, OCPError is raised:
    never a silently unconverged plan."""
    prob, params, x, y, phi, _ = _setup(scenario, start, plan_kwargs.get("altitude"))
    log, last, cpu, build = [], None, 0.0, 0.0
    for attempt in tries:
        res = _one_try(attempt, params, (x, y, phi), last, dict(plan_kwargs))
        if res is None:
            continue
        cpu, build, last = cpu + res.cpu_time_s, build + res.build_time_s, res
        ok = res.success and _flies(res, params, plan_kwargs)
        log.append(
            {"try": attempt, "status": res.status, "iterations": res.iterations, "cpu_s": res.cpu_time_s, "ok": ok}
        )
        if ok:
            break
    else:
        last = dataclasses.replace(last, success=False, status=FAILED_STATUS) if last else None
    if last is None:
        raise OCPError(f"no try applies: {list(tries)}")
    last.cpu_time_s, last.build_time_s, last.tries = cpu, build, log
    if raise_on_failure and not last.success:
        summary = ", ".join(f"{t['try']}: {t['status']}" for t in log)
        raise OCPError(
            f"IPOPT did not converge: {FAILED_STATUS} after {len(log)} tries ({summary}), "
            f"start ({x:.1f}, {y:.1f}, {phi:.3f} rad)"
        )
    return last


# ---------------------------------------------------------------------------------------------
# For `parafoil-rl plan --model ocp`


def plan_cli_result(
    scenario,
    start: Sequence[float],
    *,
    guess="geometric",
    policy_actions=None,
    max_iter: int = 300,
    fallback: bool = True,
    **plan_kwargs,
) -> dict:
    """Plan with the OCP, fly the plan in the simulator, and return the CLI's result dict
    (see the module docstring). Raises OCPError for an infeasible start or a failed solve."""
    prob, params = problem_for(scenario)
    t0 = time.perf_counter()
    if not isinstance(guess, str):
        res = plan(params, start, guess=guess, max_iter=max_iter, **plan_kwargs)
    else:
        tries = [guess] + ([t for t in ROBUST_TRIES if t != guess] if fallback else [])
        res = plan_robust(params, start, tries=tries, policy_actions=policy_actions, max_iter=max_iter, **plan_kwargs)
    plan_time = time.perf_counter() - t0
    chk = check(res, params, start)
    fl = chk.flight
    rows = [
        [
            float(fl["t"][i]),
            float(fl["x"][i]),
            float(fl["y"][i]),
            float(fl["z"][i]),
            float(fl["heading"][i]),
            float(fl["action"][i]),
        ]
        for i in range(len(fl["t"]))
    ]
    name = (
        scenario.name
        if isinstance(scenario, Scenario)
        else str(scenario)
        if not isinstance(scenario, env.EnvParams)
        else "params"
    )
    return {
        "planner": "ocp",
        "scenario": name,
        "start": [float(s) for s in start],
        "landing_point": list(chk.landing_point),
        "landing_error_m": chk.landing_error,
        "outcome": chk.outcome,
        "plan_time_s": plan_time,
        "solve_time_s": res.solve_time_s,
        "cpu_time_s": res.cpu_time_s,
        "build_time_s": res.build_time_s,
        "solver_status": res.status,
        "iterations": res.iterations,
        "guess": res.guess,
        "predicted_landing_error_m": res.predicted_landing_error,
        "trajectory_columns": ["t", "x", "y", "z", "heading", "action"],
        "trajectory": rows,
    }
