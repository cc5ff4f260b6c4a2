"""Model-predictive control: the optimal-control planner replanned every N seconds in flight.

Each replan solves the OCP (planners/ocp.py) from the current measured state (position,
altitude, heading, previous action, turn rate) with the wind and sink rate the online estimator
believes (sim/estimator.py), never the flight's true ones. It is warm-started with the previous
plan and its multipliers shifted by the steps flown (`ocp.shifted`). Between replans the plan's
actions are flown one per step. Because the wind, the sink rate and the altitude are parameters
of the NLP, a replan with a new estimate reuses the solver built for that horizon.

`plant="6dof"` flies the same controller on the 6-DOF plant (sim/plant_env.py): it plans with
the 4-DOF vehicle the plant's planners believe in (the plant's trimmed sink rate) from the
plant's 4-DOF face, and its actions go through the plant's yaw-rate tracker.

`replan_every=None` flies the OCP open loop: one plan from the start, under the scenario's wind
and the nominal vehicle, then its actions to the ground (0 once they run out).

The first plan makes the OCP's several tries (`ocp.plan_robust`, `ocp.ROBUST_TRIES`); a replan
is one warm-started solve. A failed replan (IPOPT did not converge) keeps the rest of the
previous plan; a first plan that fails every try (status `ocp.FAILED_STATUS`, counted in
`failed_solves`) falls back to the OCP's geometric guess (`ocp.geometric_guess`), as a user's autopilot
would fly its guidance law.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from parafoil_rl.planners import ocp
from parafoil_rl.sim import env, plant_env

REPLAN_EVERY = 2  # s; docs/robustness.md measures 2, 5 and 10 s
MAX_ITER = 300  # IPOPT iterations per plan, the OCP's default (warm-started replans take a few)
MARGIN = 5.0  # m of extra clearance to zones and edges: what an unknown wind moves the vehicle between replans


class MPCFlight(NamedTuple):
    outcome: int  # env outcome code
    landing_error: float  # m, NaN unless landed
    landing_point: tuple[float, float]
    decisions: int  # steps flown
    solves: int  # OCP solves (1 for open loop)
    failed_solves: int
    cpu_s: float  # process CPU time of all solves (guess + IPOPT; solver builds excluded, see build_s)
    build_s: float  # symbolic solver builds paid during this flight (once per horizon, then cached)
    trajectory: list  # rows (t, x, y, z, heading_rad, action) of the flight; action NaN on the last row


_step = jax.jit(env.step)
_plant_step = jax.jit(plant_env.step)


def _flown(params: env.EnvParams, start, disturbance_key, plant: str):
    """What a flight on `plant` needs: the 4-DOF params the OCP plans with, the first state, the
    step (state, action) -> state, the state's 4-DOF face, and the flight's step budget."""
    if plant_env.check_plant(plant) == "6dof":
        pp = plant_env.make_params(params)
        state = plant_env.state_at(start[0], start[1], start[2], pp, disturbance_key)
        return pp.env, state, lambda s, a: _plant_step(None, s, a, pp)[1], lambda s: s.flight, plant_env.max_steps(pp)
    state = env.state_at(start[0], start[1], start[2], params, disturbance_key)
    return params, state, lambda s, a: _step(None, s, a, params)[1], lambda s: s, env.max_steps(params)


def _belief_params(params: env.EnvParams, state: env.EnvState) -> env.EnvParams:
    """The nominal model under the planner's belief: the estimated wind and sink rate."""
    nominal = params._replace(disturbance=None)
    if state.estimate is None:
        return nominal
    vehicle = nominal.vehicle._replace(sink_rate=float(state.estimate.sink_rate))
    return nominal._replace(wind=np.asarray(state.estimate.wind, np.float32), vehicle=vehicle)


def _solve(belief: env.EnvParams, start, result, since: int, first: bool, **kw) -> ocp.OCPResult:
    """The first plan with the OCP's several tries (`ocp.plan_robust`: one solve in the counts),
    a replan warm-started from the previous plan shifted by the steps flown since (one try: it is
    cheap and a failed one keeps the rest of the previous plan), or from the geometric guess after
    a failed first plan."""
    if first:
        return ocp.plan_robust(belief, start, **kw)
    if result is None:
        return ocp.plan(belief, start, guess="geometric", **kw)
    guess, warm = ocp.shifted(result, since)
    return ocp.plan(belief, start, guess=guess, warm=warm, **kw)


def fly(
    params: env.EnvParams,
    start,
    disturbance_key=None,
    replan_every: int | None = REPLAN_EVERY,
    max_iter: int = MAX_ITER,
    margin: float = MARGIN,
    plant: str = "4dof",
) -> MPCFlight:
    """One flight from `start` = (x, y, heading_rad): MPC every `replan_every` steps (None: open
    loop), on `plant` ("4dof", or "6dof": the plant built from `params`)."""
    params, flown_state, step, face, n_steps = _flown(params, start, disturbance_key, plant)
    state = face(flown_state)
    plan: np.ndarray = np.zeros(0)  # the actions of the plan being flown, from its start
    result = None  # the OCP result behind `plan` (for the warm start); None for a fallback plan
    since = 0  # steps flown since `plan` was made
    last_solve, solves, failed, cpu, build, flown = 0, 0, 0, 0.0, 0.0, 0
    rows = []
    for k in range(n_steps):
        if bool(state.done):
            break
        if k == 0 or (replan_every is not None and k - last_solve >= replan_every):
            belief = _belief_params(params, state)
            try:
                new = _solve(
                    belief,
                    (float(state.x), float(state.y), float(state.heading)),
                    result,
                    since,
                    k == 0,
                    altitude=float(state.z),
                    prev_action=float(state.prev_action),
                    turn_rate=float(state.turn_rate),
                    max_iter=max_iter,
                    extra_margin=margin,
                    raise_on_failure=False,
                )
                cpu, build = cpu + new.cpu_time_s, build + new.build_time_s
            except ocp.OCPError:  # e.g. the belief puts the vehicle where the OCP cannot start
                new = None
            solves, last_solve = solves + 1, k
            if new is not None and new.success:
                result, plan, since = new, new.actions, 0
            else:
                failed += 1
                if k == 0:  # no plan yet: fly the guidance guess the OCP starts from
                    prob, _ = ocp.problem_for(belief)
                    x, y, phi, z = (float(v) for v in (state.x, state.y, state.heading, state.z))
                    plan, since = ocp.geometric_guess(prob, x, y, phi, z), 0
                # otherwise keep flying the rest of the previous plan
        action = float(plan[since]) if since < len(plan) else 0.0
        rows.append([float(v) for v in (state.time, state.x, state.y, state.z, state.heading)] + [action])
        flown_state = step(flown_state, np.float32(action))
        state = face(flown_state)
        since, flown = since + 1, flown + 1
    err = float(state.landing_error)
    rows.append([float(v) for v in (state.time, state.x, state.y, state.z, state.heading)] + [float("nan")])
    return MPCFlight(
        outcome=int(state.outcome),
        landing_error=err,
        landing_point=(float(state.x), float(state.y)),
        decisions=flown,
        solves=solves,
        failed_solves=failed,
        cpu_s=cpu,
        build_s=build,
        trajectory=rows,
    )
