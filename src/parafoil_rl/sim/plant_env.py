"""The functional environment on the 6-DOF plant: `reset`, `state_at`, `step` and
`observation` with the signatures of sim/env.py, so that every planner flies the plant unchanged.

Each decision period (dt = 1 s) the planner's action goes to the yaw-rate tracker
(sim/inner_loop.py), which sets the asymmetric brake N_CONTROL times (a zero-order hold), and
the plant (sim/plant6dof.py) is integrated with RK4 between updates. The state carries the
4-DOF face (`flight`, an `env.EnvState`: position, heading, time, outcome, ...) so that
`env.observation`, the scorer and the plots read it as they read a 4-DOF flight, and the
plant's 12 states and the tracker's integrator beside it.

The scenario's vehicle is reconciled with the plant as docs/plant.md, "Scenarios", describes:
the Snowflake's payload mass (and inertia) is scaled so that its straight trimmed airspeed is
the scenario's, and the tracker saturates at the scenario's maximum turn rate. The plant's own
sink rate follows from its glide ratio.

Disturbances (sim/disturbance.py) map onto the plant as `true_plant` and `true_wind` describe:
the wind (bias, gust, shear) exactly as the 4-DOF model flies it, held over each decision; the
airspeed error as a wing-loading change, the sink-rate error as a drag change, the yaw-rate
bias as a rigging asymmetry (a constant brake offset, which the tracker's integrator fights).
An actuator lag is refused. The planner's estimate (sim/estimator.py) learns from the face.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env, estimator, inner_loop
from parafoil_rl.sim import plant6dof as plant
from parafoil_rl.sim.dynamics import points_leave_area, segments_hit_circles
from parafoil_rl.sim.reward import distance_to_target

PLANTS = ("4dof", "6dof")  # the model flown: the 4-DOF kinematic model (docs/model.md), this plant (docs/plant.md)


def check_plant(plant: str, name: str = "plant") -> str:
    """`plant` if it names a model to fly, else a ValueError naming `name` and the choices."""
    if plant not in PLANTS:
        raise ValueError(f"{name} must be one of {', '.join(PLANTS)}, got {plant!r}")
    return plant


N_CONTROL = 20  # tracker updates (and RK4 steps) per decision: 0.05 s at dt = 1 s


class PlantEnvParams(NamedTuple):
    """A scenario flown on the plant: the 4-DOF params (area, zones, target, wind, reward, and the
    vehicle the planner believes in), the plant, the tracker, and the plant's trimmed glide."""

    env: env.EnvParams
    plant: plant.PlantParams
    tracker: inner_loop.TrackerParams
    trim: plant.PlantState  # straight trimmed glide heading north at the origin


class PlantEnvState(NamedTuple):
    flight: env.EnvState  # the 4-DOF face: what the observation and the scorer read
    plant: plant.PlantState
    integral: jax.Array  # the tracker's integrated yaw-rate error, rad


@functools.lru_cache(maxsize=16)
def scaled_plant(airspeed: float) -> tuple[plant.PlantParams, plant.PlantState, float]:
    """(plant, trimmed state, full-brake turn rate): the Snowflake with its mass and inertia scaled
    by (airspeed / V0)^2, V0 its own trimmed horizontal airspeed, so that it trims at `airspeed`.

    Forces scale with V^2 and the weight with the mass, so the trimmed glide (its angles and
    glide ratio) is unchanged and the speed scales exactly; scaling the inertia with the mass
    keeps the ratio of aerodynamic to inertial moments (docs/plant.md, "Scenarios")."""
    base = plant.PlantParams()
    v0 = float(_trim(base, 0.0).horizontal_speed)
    k = (airspeed / v0) ** 2
    pp = base._replace(mass=base.mass * k, ixx=base.ixx * k, iyy=base.iyy * k, izz=base.izz * k, ixz=base.ixz * k)
    straight, full = _trim(pp, 0.0), _trim(pp, 1.0)
    return pp, jax.tree_util.tree_map(np.asarray, straight.state), abs(float(full.turn_rate))


@jax.jit
def _trim(pp, da):
    return plant.trim(pp, 0.0, da)


def make_params(scenario, disturbance=None, derive_sink: bool = True, levels=(1.0, 1.0)) -> PlantEnvParams:
    """The plant's params for `scenario` (a Scenario, a name or path, or ready `env.EnvParams`).

    With `derive_sink` (the default) the 4-DOF vehicle the planner's observation believes in
    gets the plant's trimmed sink rate (its airspeed is the scenario's by construction, its
    turn rate the tracker's saturation): docs/plant.md, "Scenarios". Without it the planner
    believes the scenario's own sink rate and meets a steeper glide than it expects."""
    ep = scenario if isinstance(scenario, env.EnvParams) else env.make_params(scenario)
    if disturbance is not None:
        ep = env.with_disturbance(ep, disturbance, levels)
    if ep.disturbance is not None and float(ep.disturbance.actuator_lag) > 0.0:
        raise NotImplementedError("the 6-DOF plant does not model an actuator lag yet (docs/plant.md)")
    v = ep.vehicle
    pp, trim_state, full_rate = scaled_plant(float(v.airspeed))
    tracker = inner_loop.for_plant(float(v.max_turn_rate), full_rate)
    f32 = lambda t: jax.tree_util.tree_map(lambda a: jnp.float32(a), t)  # noqa: E731
    out = PlantEnvParams(env=ep, plant=f32(pp), tracker=f32(tracker), trim=f32(trim_state))
    if derive_sink:
        out = out._replace(env=ep._replace(vehicle=v._replace(sink_rate=jnp.float32(trim_sink_rate(out)))))
    return out


def trim_sink_rate(params: PlantEnvParams) -> float:
    """The plant's straight trimmed sink rate (m/s); needs concrete params."""
    k = plant.derivatives(params.trim, 0.0, 0.0, jnp.zeros(2), params.plant)
    return float(k.d)


def max_steps(params: PlantEnvParams) -> int:
    """Decision steps of a full flight: turning only sinks faster than the straight glide, so
    altitude / straight sink bounds it (for the slowest sink a disturbance can draw); a few
    steps spare cover the start's transient and the gusts."""
    dt = float(params.env.vehicle.dt)
    sink = trim_sink_rate(params) * disturbance_model.slowest_sink_scale(params.env.disturbance)
    return int(math.ceil(float(params.env.altitude) / sink / dt)) + 5


def state_at(x, y, heading, params: PlantEnvParams, disturbance_key=None) -> PlantEnvState:
    """A trimmed straight glide from (x, y) with project `heading` (rad) at the scenario altitude
    (the nominal trim: a disturbed vehicle settles to its own within seconds). Under a
    disturbance, `disturbance_key` draws the flight's (as env.state_at)."""
    flight = env.state_at(x, y, heading, params.env, disturbance_key)
    t = params.trim
    s = t._replace(n=flight.x + 0.0 * t.n, e=-flight.y + 0.0 * t.e, d=-flight.z + 0.0 * t.d, yaw=-flight.heading)
    return PlantEnvState(flight=flight, plant=s, integral=jnp.zeros_like(flight.x))


def reset(key, params: PlantEnvParams):
    """A random start (env.sample_start), trimmed. Returns (obs, state)."""
    state = state_at(*env.sample_start(key, params.env), params)
    return observation(state, params), state


def observation(state: PlantEnvState, params: PlantEnvParams):
    """The planner's observation: env.observation of the 4-DOF face."""
    return env.observation(state.flight, params.env)


def euler_yaw_rate(s: plant.PlantState):
    """The Euler yaw rate (rad/s, NED) of a plant state: the heading rate the planner commands."""
    return (s.q * jnp.sin(s.roll) + s.r * jnp.cos(s.roll)) / jnp.cos(s.pitch)


def true_wind(state: PlantEnvState, params: PlantEnvParams):
    """The wind flown over this decision, NED (n, e): the scenario's, or the flight's true one."""
    dp, fl = params.env.disturbance, state.flight
    w = params.env.wind if dp is None else disturbance_model.true_wind(params.env.wind, fl.z, fl.disturbance, dp)
    return jnp.stack([w[0], -w[1]])  # project (x, y) -> NED (n, e)


def true_plant(state: PlantEnvState, params: PlantEnvParams):
    """(plant params, brake offset) this flight really flies. Under a disturbance: the airspeed
    scale k as wing loading (mass and inertia x k^2, so the trim speed scales by k), the sink
    scale s as drag (CD0 and CDα² x s: sink / speed = CD / CL, so the sink scales by about s),
    the yaw-rate bias as a constant asymmetric brake of bias / full-brake turn rate."""
    pp, dp = params.plant, params.env.disturbance
    if dp is None:
        return pp, 0.0
    fd = state.flight.disturbance
    k2 = fd.airspeed_scale**2
    pp = pp._replace(
        mass=pp.mass * k2, ixx=pp.ixx * k2, iyy=pp.iyy * k2, izz=pp.izz * k2, ixz=pp.ixz * k2,
        cd0=pp.cd0 * fd.sink_scale, cda2=pp.cda2 * fd.sink_scale,
    )  # fmt: skip
    # k_ff is 1 / (full-brake yaw rate); a counterclockwise (project) bias is a negative yaw rate
    return pp, -fd.yaw_rate_bias * params.tracker.k_ff


def fly_decision(state: PlantEnvState, action, params: PlantEnvParams, n_rk: int = 1):
    """Fly one decision period under the tracker: (plant state, integral, points (N_CONTROL + 1, 3)
    x, y, z-up at each tracker update). `n_rk` RK4 steps per update (more for a reference)."""
    h = params.env.vehicle.dt / N_CONTROL
    wind = true_wind(state, params)
    pp, offset = true_plant(state, params)
    r_cmd = inner_loop.yaw_rate_command(action, params.tracker)

    def period(carry, _):
        s, integral = carry
        da, integral = inner_loop.brake(r_cmd, euler_yaw_rate(s), integral, h, params.tracker)
        s = plant.fly_open_loop(s, 0.0, jnp.clip(da + offset, -1.0, 1.0), wind, h, n_rk, pp)
        return (s, integral), jnp.stack([s.n, -s.e, -s.d])

    (s, integral), pts = jax.lax.scan(period, (state.plant, state.integral), None, length=N_CONTROL)
    start = jnp.stack([state.plant.n, -state.plant.e, -state.plant.d])
    return s, integral, jnp.concatenate([start[None], pts], axis=0)


def landing_cut(points):
    """(landed, points with everything past z = 0 replaced by the landing point, fraction of the
    period flown). The landing point is interpolated linearly on the update where z crosses 0."""
    z = points[:, 2]
    below = z <= 0.0
    landed = jnp.any(below)
    k = jnp.maximum(jnp.argmax(below), 1)
    z0, z1 = z[k - 1], z[k]
    t = jnp.clip(z0 / jnp.maximum(z0 - z1, 1e-9), 0.0, 1.0)
    hit = points[k - 1] + t * (points[k] - points[k - 1])
    idx = jnp.arange(points.shape[0])
    cut = jnp.where((landed & (idx >= k))[:, None], hit[None, :], points)
    frac = jnp.where(landed, (k - 1 + t) / (points.shape[0] - 1), 1.0)
    return landed, cut, frac


def step(key, state: PlantEnvState, action, params: PlantEnvParams, n_rk: int = 1):
    """Advance one decision period on the plant. Returns (obs, next_state, reward, done, info),
    as env.step; a state already done stays as it is, with reward 0."""
    del key
    raw = jnp.reshape(jnp.asarray(action, jnp.float32), ())
    a = jnp.clip(raw, -1.0, 1.0)
    ep, fl = params.env, state.flight
    s1, integral, points = fly_decision(state, a, params, n_rk)
    landed, cut, frac = landing_cut(points)
    x1, y1, z1 = cut[-1, 0], cut[-1, 1], jnp.where(landed, 0.0, cut[-1, 2])
    hit_zone = segments_hit_circles(cut[:, :2], ep.zones[:, :2], ep.zones[:, 2])
    left_area = points_leave_area(cut[:, :2], ep.area)
    crashed = hit_zone | left_area
    error = distance_to_target(x1, y1, ep.target)
    reward = env.move_reward(fl, a, x1, y1, z1, error, crashed, landed, ep)
    phi1 = jnp.mod(-s1.yaw, 2 * jnp.pi)
    h = ep.vehicle.dt * frac
    turned = jnp.mod(phi1 - fl.heading + jnp.pi, 2 * jnp.pi) - jnp.pi
    outcome = jnp.where(
        hit_zone, env.NO_FLY_ZONE, jnp.where(left_area, env.OUT_OF_AREA, jnp.where(landed, env.LANDED, 0))
    )
    invalid = ~(jnp.isfinite(raw) & jnp.isfinite(x1) & jnp.isfinite(y1) & jnp.isfinite(z1) & jnp.isfinite(phi1))
    outcome = jnp.where(invalid, env.INVALID, outcome)
    moved_flight = env.EnvState(
        x=x1,
        y=y1,
        z=z1,
        heading=phi1,
        prev_action=a,
        turn_rate=turned / ep.vehicle.dt,
        time=fl.time + h,
        done=crashed | landed | invalid,
        outcome=outcome.astype(jnp.int32),
        landing_error=jnp.where(outcome == env.LANDED, error, jnp.nan),
    )
    dp = ep.disturbance
    command = a * ep.vehicle.max_turn_rate  # the control turn rate: the estimator's bias is the rest
    if dp is not None:  # the gust moves on; the planner's estimate learns from the measured step
        moved_flight = moved_flight._replace(
            disturbance=disturbance_model.advance(fl.disturbance, h, dp),
            estimate=estimator.update(
                fl.estimate, fl.x, fl.y, fl.z, fl.heading, x1, y1, z1, phi1, h, ep.vehicle.airspeed, command
            ),
        )
    moved = PlantEnvState(flight=moved_flight, plant=s1, integral=integral)
    nxt = jax.tree_util.tree_map(lambda old, new: jnp.where(fl.done, old, new), state, moved)
    reward = jnp.where(fl.done, 0.0, jnp.where(invalid, ep.M, reward))
    return observation(nxt, params), nxt, reward, nxt.flight.done, env.info(nxt.flight)
