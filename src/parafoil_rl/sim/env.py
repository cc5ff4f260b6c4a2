"""The functional environment, in the gymnax style: pure `reset(key, params)` and
`step(key, state, action, params)`, with the scenario as data (`EnvParams`).

This is the one implementation of the dynamics and the reward; the Gymnasium env
(`gym_env.py`), the batch rollout, the agents and the optimal-control check all call it.
We do not subclass gymnax's `Environment`: gymnax depends on Flax, and its base class adds
an auto-reset we do not want here (the training loop resets explicitly, and evaluation
needs the terminal state).

Actions are clipped to [-1, 1]. Under `jit` a NaN action cannot raise: a non-finite action or
state ends the flight with outcome `invalid` (never `landed`). The Gymnasium face and the CLI
also check for it and raise `ValueError` before it gets here.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import gymnasium.spaces
import jax
import jax.numpy as jnp
import numpy as np

from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import estimator
from parafoil_rl.sim.dynamics import (
    VehicleParams,
    applied_turn_rate,
    path_crash_check,
    propagate,
    step_duration,
)
from parafoil_rl.sim.reward import (
    clearance_potential,
    distance_to_target,
    glide_mismatch,
    precision_terminal_reward,
    shaping_reward,
    terminal_reward,
)
from parafoil_rl.sim.scenario import Scenario, load_scenario

# Outcome codes carried in the state.
# INVALID: a non-finite action or state (a diverged policy, bad input); a failure, never "landed".
FLYING, LANDED, NO_FLY_ZONE, OUT_OF_AREA, INVALID = 0, 1, 2, 3, 4
OUTCOMES = ("flying", "landed", "no_fly_zone", "out_of_area", "invalid")

N_SUBSTEPS = 8  # chords per step for the crash check (see model.path_points)
N_ZONE_OBS = 4  # nearest no-fly zones in the observation; fewer are padded, more are ignored
OBS_SCALE = 500.0  # m; fixed, so a metre means the same to a policy in every scenario
FINE_SCALE = 25.0  # m; tanh(./25) features resolve the last metres of the approach
OBS_SIZE = 18 + 3 * N_ZONE_OBS + 4
OBS_NAMES = (
    [
        "target_dx",
        "target_dy",
        "target_forward",
        "target_left",
        "target_distance",
        "target_forward_fine",
        "target_left_fine",
        "target_bearing_cos",
        "target_bearing_sin",
        "glide_distance",
        "glide_mismatch",
        "glide_mismatch_fine",
        "heading_cos",
        "heading_sin",
        "previous_action",
        "turn_rate",
        "wind_x",
        "wind_y",
    ]
    + [f"zone{i}_{k}" for i in range(N_ZONE_OBS) for k in ("forward", "left", "clearance")]
    + ["edge_west", "edge_east", "edge_south", "edge_north"]
)
assert len(OBS_NAMES) == OBS_SIZE
# The observation's layout and meaning: bump it with any change to OBS_NAMES, their order, their
# scaling or how one is computed (an exported ONNX file records it; tests/policy/test_onnx_metadata.py
# pins the names of this version).
OBS_VERSION = 1


class EnvParams(NamedTuple):
    """A scenario as arrays: what `reset` and `step` need, and nothing they do not."""

    vehicle: VehicleParams
    area: jax.Array  # (4,) x_min, x_max, y_min, y_max
    target: jax.Array  # (2,)
    zones: jax.Array  # (Z, 3) x, y, radius; padded with radius -1 to Z >= N_ZONE_OBS
    wind: jax.Array  # (2,)
    altitude: jax.Array  # start altitude z0
    K: jax.Array
    M: jax.Array
    wind_aware: jax.Array  # bool
    reward: RewardParams
    # `reset` draws the start altitude from U(start_altitude_low, altitude): the training loop's
    # exploring starts (learn/agents.py, start_altitude_min). Equal to `altitude` everywhere else.
    start_altitude_low: jax.Array
    # with exploring starts, raise a start's altitude to at least what a still-air glide to the
    # target needs (capped at `altitude`), so low starts are landings the policy can still make
    start_reachable: jax.Array  # bool
    # the disturbance flown (sim/disturbance.py); None: the nominal model, exactly
    disturbance: disturbance_model.DisturbanceParams | None = None


class RewardParams(NamedTuple):
    """The reward's kind and constants beyond K, M and wind_aware (scenario [reward] table)."""

    precision: jax.Array  # bool: the precision reward (True) or the paper's (False)
    precision_scale: jax.Array
    precision_weight: jax.Array
    clearance_weight: jax.Array
    clearance_margin: jax.Array
    shaping_gamma: jax.Array


class EnvState(NamedTuple):
    x: jax.Array
    y: jax.Array
    z: jax.Array
    heading: jax.Array  # rad, in [0, 2 pi)
    prev_action: jax.Array
    turn_rate: jax.Array  # control turn rate flown in the last step (differs from command under lag)
    time: jax.Array
    done: jax.Array  # bool
    outcome: jax.Array  # int32, one of the outcome codes
    landing_error: jax.Array  # m; NaN until landed
    # with a disturbance (None without): the flight's hidden truth, and what the planner estimates
    disturbance: disturbance_model.FlightDisturbance | None = None
    estimate: estimator.Estimate | None = None


def make_params(scenario: Scenario | str, disturbance=None, levels=(1.0, 1.0)) -> EnvParams:
    """Turn a `Scenario` (or a scenario name / path) into `EnvParams`, optionally with a
    `disturbance` (a `Disturbance`, or a shipped name / path; see `with_disturbance`)."""
    if disturbance is not None:
        return with_disturbance(make_params(scenario), disturbance, levels)
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario)
    v, f = scenario.vehicle, np.float32  # built on the host and sent in one transfer: no program per leaf
    vehicle = VehicleParams(
        airspeed=f(v.airspeed),
        sink_rate=f(v.sink_rate),
        max_turn_rate=f(v.airspeed / v.min_turn_radius),
        yaw_rate_bias=f(v.yaw_rate_bias),
        actuator_lag=f(v.actuator_lag),
        dt=f(v.dt),
    )
    zones = np.full((max(N_ZONE_OBS, len(scenario.zones)), 3), [0.0, 0.0, -1.0], dtype=np.float32)
    for i, z in enumerate(scenario.zones):
        zones[i] = (z.x, z.y, z.radius)
    return jax.device_put(
        EnvParams(
            vehicle=vehicle,
            area=np.asarray(scenario.area, np.float32),
            target=np.asarray(scenario.target, np.float32),
            zones=zones,
            wind=np.asarray(scenario.wind, np.float32),
            altitude=f(scenario.altitude),
            K=f(scenario.reward.K),
            M=f(scenario.reward.M),
            wind_aware=np.asarray(scenario.reward.wind_aware),
            reward=RewardParams(
                precision=np.asarray(scenario.reward.kind == "precision"),
                precision_scale=f(scenario.reward.precision_scale),
                precision_weight=f(scenario.reward.precision_weight),
                clearance_weight=f(scenario.reward.clearance_weight),
                clearance_margin=f(scenario.reward.clearance_margin),
                shaping_gamma=f(scenario.reward.shaping_gamma),
            ),
            start_altitude_low=f(scenario.altitude),
            start_reachable=np.asarray(False),
        )
    )


def with_exploring_starts(params: EnvParams, low_fraction, reachable: bool = True) -> EnvParams:
    """`params` whose `reset` draws the start altitude uniformly in [low_fraction, 1] x altitude
    (and, if `reachable`, at least the height a still-air glide to the target needs).

    Training with low starts fills the replay buffer with many more final approaches and
    landings per step than full-height flights do (docs/design.md, "Exploring starts")."""
    return params._replace(
        start_altitude_low=params.altitude * jnp.float32(low_fraction), start_reachable=jnp.asarray(reachable)
    )


def with_disturbance(params: EnvParams, disturbance, levels=(1.0, 1.0)) -> EnvParams:
    """`params` that fly `disturbance` (a `Disturbance`, a shipped name or a path; None or calm:
    the nominal model). `levels` = (low, high): each flight scales the disturbance by a level
    drawn uniformly in that range (domain randomization; (1, 1) flies it as written)."""
    d = disturbance_model.load_disturbance(disturbance)
    if d.is_calm or float(levels[1]) == 0.0:
        return params._replace(disturbance=None)
    return params._replace(disturbance=disturbance_model.to_params(d, float(params.altitude), levels))


def max_steps(params: EnvParams) -> int:
    """Number of steps of a full flight (the last one cut at landing), for the slowest sink rate
    the disturbance can draw. Needs concrete params."""
    sink = float(params.vehicle.sink_rate) * disturbance_model.slowest_sink_scale(params.disturbance)
    return int(np.ceil(float(params.altitude) / sink / float(params.vehicle.dt) - 1e-6))


def observation_space(params: EnvParams) -> gymnasium.spaces.Box:
    """The observation: OBS_SIZE unbounded float32 values (names in OBS_NAMES)."""
    del params  # the same layout for every scenario
    return gymnasium.spaces.Box(-np.inf, np.inf, (OBS_SIZE,), np.float32)


def action_space(params: EnvParams) -> gymnasium.spaces.Box:
    """The action: one float in [-1, 1], the commanded turn rate as a share of the maximum."""
    del params
    return gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)


def __getattr__(name: str):
    """`default_params`: the parameters of the paper's environment 1, built on first use."""
    if name == "default_params":
        global default_params
        with jax.ensure_compile_time_eval():  # concrete arrays, even when first asked for under jit
            default_params = make_params("env1")
        return default_params
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ---------------------------------------------------------------------------------------------
# Reset


def state_at(x, y, heading, params: EnvParams, disturbance_key=None) -> EnvState:
    """The state at the start of a flight from (x, y) with `heading` (rad), at the scenario altitude.

    With a disturbance, `disturbance_key` (a PRNG key) draws the flight's wind and vehicle: the
    same key gives the same disturbance to every planner."""
    f = jnp.float32
    extra = {}
    if params.disturbance is not None:
        if disturbance_key is None:
            raise ValueError("these params fly a disturbance: state_at needs a disturbance_key (a PRNG key)")
        extra = {
            "disturbance": disturbance_model.draw(disturbance_key, params.disturbance),
            "estimate": estimator.initial(params.wind, params.vehicle.sink_rate, params.vehicle.yaw_rate_bias),
        }
    return EnvState(
        x=f(x),
        y=f(y),
        z=params.altitude,
        heading=jnp.mod(f(heading), 2 * jnp.pi),
        prev_action=f(0.0),
        turn_rate=f(0.0),
        time=f(0.0),
        done=jnp.bool_(False),
        outcome=jnp.int32(FLYING),
        landing_error=f(jnp.nan),
        **extra,
    )


def disturbance_keys(key, n: int):
    """(n, 2) PRNG keys, one per flight, for the disturbance draws of a batch of starts."""
    return jax.random.split(jax.random.fold_in(key, 0xD15), n)


def in_zone(x, y, params: EnvParams):
    d2 = (params.zones[:, 0] - x) ** 2 + (params.zones[:, 1] - y) ** 2
    return jnp.any((d2 < params.zones[:, 2] ** 2) & (params.zones[:, 2] > 0))


def sample_start(key, params: EnvParams):
    """(x, y, heading): position uniform over the area outside every zone, heading uniform."""
    a = params.area

    def draw(k):
        kx, ky = jax.random.split(k)
        return (jax.random.uniform(kx, minval=a[0], maxval=a[1]), jax.random.uniform(ky, minval=a[2], maxval=a[3]))

    def cond(carry):
        _, x, y, tries = carry
        return in_zone(x, y, params) & (tries < 100_000)  # bounded: scenarios keep >= 1% free

    def body(carry):
        k, _, _, tries = carry
        k, sub = jax.random.split(k)
        return (k, *draw(sub), tries + 1)

    key, kpos, khead = jax.random.split(key, 3)
    _, x, y, _ = jax.lax.while_loop(cond, body, (key, *draw(kpos), jnp.int32(0)))
    heading = jax.random.uniform(khead, minval=0.0, maxval=2 * jnp.pi)
    return x, y, heading


def reset(key, params: EnvParams):
    """Start a flight from a random start (docs/model.md, "Scenarios"). Returns (obs, state)."""
    state = state_at(*sample_start(key, params), params, jax.random.fold_in(key, 11))
    # exploring starts; the altitude key is folded in, so the (x, y, heading) draw is unchanged
    z0 = jax.random.uniform(jax.random.fold_in(key, 7), minval=params.start_altitude_low, maxval=params.altitude)
    reach = distance_to_target(state.x, state.y, params.target) * params.vehicle.sink_rate / params.vehicle.airspeed
    z0 = jnp.where(params.start_reachable, jnp.minimum(jnp.maximum(z0, reach), params.altitude), z0)
    state = state._replace(z=jnp.where(params.start_altitude_low < params.altitude, z0, params.altitude))
    return observation(state, params), state


# ---------------------------------------------------------------------------------------------
# Step


def _mismatch(x, y, z, params: EnvParams, wind=None, sink_rate=None):
    """Glide mismatch for the scenario's wind and the nominal vehicle (the reward's), or for a
    believed `wind` and `sink_rate` (the observation's, under a disturbance)."""
    wind = params.wind if wind is None else wind
    sink_rate = params.vehicle.sink_rate if sink_rate is None else sink_rate
    return glide_mismatch(x, y, z, params.target, wind, params.vehicle.airspeed, sink_rate, params.wind_aware)


def _scalar_action(action) -> jax.Array:
    """The action as a float32 scalar; one ValueError at trace time for a wrong shape or type
    (the same words as the Gymnasium envs). A NaN cannot be refused inside jit: the Gymnasium
    envs refuse it before the step."""
    try:
        shape, dtype = jnp.shape(action), jnp.result_type(action)
    except TypeError:
        raise ValueError(f"action must be a real number, got {type(action).__name__}") from None
    if math.prod(shape) != 1:
        raise ValueError(f"action must be a single number (shape (1,) or ()), got shape {shape}")
    if not (jnp.issubdtype(dtype, jnp.floating) or jnp.issubdtype(dtype, jnp.integer)):
        raise ValueError(f"action must be a real number, got dtype {dtype}")
    return jnp.reshape(action, ()).astype(jnp.float32)


def step(key, state: EnvState, action, params: EnvParams):
    """Advance one decision period. Returns (obs, next_state, reward, done, info).

    `key` is unused (the model is deterministic) and kept for the gymnax signature. A state
    that is already done stays as it is, with reward 0, so fixed-length scans are safe.
    """
    del key
    next_state, reward = _transition(state, action, params, with_reward=True)
    return observation(next_state, params), next_state, reward, next_state.done, info(next_state)


def next_state(state: EnvState, action, params: EnvParams) -> EnvState:
    """`step`'s next state alone, without its reward and observation: what a planner that
    predicts with the model (the shield, belief.tube_exits) needs. The same operations as
    `step`, so the same bits; a smaller program to compile where it is inlined many times."""
    return _transition(state, action, params, with_reward=False)[0]


def _transition(state: EnvState, action, params: EnvParams, with_reward: bool):
    """(next state, reward or None) of one decision period; `with_reward` is static."""
    dp = params.disturbance
    if dp is None:  # the nominal model: the vehicle flies as modelled, in the scenario's wind
        vehicle, wind = params.vehicle, params.wind
    else:  # the flight's hidden truth (sim/disturbance.py), held over the step
        vehicle = disturbance_model.true_vehicle(params.vehicle, state.disturbance, dp)
        wind = disturbance_model.true_wind(params.wind, state.z, state.disturbance, dp)
    raw = _scalar_action(action)
    a = jnp.clip(raw, -1.0, 1.0)
    h = step_duration(state.z, vehicle)
    # this step reaches z = 0; the 1 mm absorbs float32 drift of z when z0 is a multiple of v_z dt
    landed = state.z <= vehicle.sink_rate * vehicle.dt * (1.0 + 1e-6) + 1e-3
    rate = applied_turn_rate(a, state.turn_rate, h, vehicle)

    x1, y1, z1, phi1 = propagate(state.x, state.y, state.z, state.heading, rate, h, wind, vehicle)
    z1 = jnp.where(landed, 0.0, z1)
    # Same test as segments_hit_circles / points_leave_area on path_points(..., N_SUBSTEPS),
    # unrolled for speed (see model.path_crash_check).
    hit_zone, left_area = path_crash_check(
        state.x, state.y, state.heading, rate, h, wind, vehicle, params.zones, params.area, N_SUBSTEPS
    )
    crashed = hit_zone | left_area
    error = distance_to_target(x1, y1, params.target)
    outcome = jnp.where(hit_zone, NO_FLY_ZONE, jnp.where(left_area, OUT_OF_AREA, jnp.where(landed, LANDED, FLYING)))
    invalid = ~(jnp.isfinite(raw) & jnp.isfinite(x1) & jnp.isfinite(y1) & jnp.isfinite(z1) & jnp.isfinite(phi1))
    outcome = jnp.where(invalid, INVALID, outcome)
    done = crashed | landed | invalid
    moved = EnvState(
        x=x1,
        y=y1,
        z=z1,
        heading=jnp.mod(phi1, 2 * jnp.pi),
        prev_action=a,
        turn_rate=rate,
        time=state.time + h,
        done=done,
        outcome=outcome.astype(jnp.int32),
        landing_error=jnp.where(outcome == LANDED, error, jnp.nan),
    )
    if dp is not None:  # the gust moves on; the planner's estimate learns from the measured step
        moved = moved._replace(
            disturbance=disturbance_model.advance(state.disturbance, h, dp),
            estimate=estimator.update(
                state.estimate,
                state.x,
                state.y,
                state.z,
                state.heading,
                x1,
                y1,
                z1,
                phi1,
                h,
                params.vehicle.airspeed,
                rate,
            ),
        )
    next_state = jax.tree_util.tree_map(lambda old, new: jnp.where(state.done, old, new), state, moved)
    if not with_reward:
        return next_state, None
    reward = jnp.where(invalid, params.M, move_reward(state, a, x1, y1, z1, error, crashed, landed, params))
    return next_state, jnp.where(state.done, 0.0, reward)


def move_reward(state: EnvState, a, x1, y1, z1, error, crashed, landed, params: EnvParams):
    """The reward of the move from `state` to (x1, y1, z1) under action `a` (before a done state's
    0): shaping, clearance shaping, the terminal reward at landing error `error`, M on a crash.
    The 6-DOF plant's env (sim/plant_env.py) pays its moves with it too."""
    d_now = jnp.abs(_mismatch(state.x, state.y, state.z, params))
    d_next = jnp.abs(_mismatch(x1, y1, z1, params))
    r = shaping_reward(d_now, d_next, a, state.prev_action)
    rp = params.reward
    final = jnp.where(
        rp.precision,
        precision_terminal_reward(error, params.K, params.M, rp.precision_scale, rp.precision_weight),
        terminal_reward(error, params.K, params.M),
    )
    # potential-based clearance shaping gamma Phi(s') - Phi(s), with Phi = 0 at a terminal state
    phi_now = clearance_potential(clearance_terms(state.x, state.y, params), rp.clearance_margin, rp.clearance_weight)
    phi_next = clearance_potential(clearance_terms(x1, y1, params), rp.clearance_margin, rp.clearance_weight)
    phi_next = jnp.where(crashed | landed, 0.0, phi_next)
    r = r + jnp.where(rp.precision, rp.shaping_gamma * phi_next - phi_now, 0.0)
    return jnp.where(crashed, params.M, jnp.where(landed, r + final, r))


def clearance_terms(x, y, params: EnvParams) -> list:
    """Clearance (m) from (x, y) to every zone (padding zones: 1e6), then to the four edges: a
    list of arrays shaped like x. Kept apart, not stacked: under `vmap` the reward's sum over a
    stacked array goes to a library call (XNNPACK) that costs more than the rest of the reward."""
    z, a = params.zones, params.area
    zone = [
        jnp.where(z[j, 2] > 0, jnp.sqrt((z[j, 0] - x) ** 2 + (z[j, 1] - y) ** 2) - z[j, 2], 1e6)
        for j in range(z.shape[0])
    ]
    return zone + [x - a[0], a[1] - x, y - a[2], a[3] - y]


def preview_reward(state: EnvState, action, params: EnvParams):
    """The reward `action` would earn from `state`, without committing the step (ITD3's step 6).

    `step` is pure, so this is only `step` with the next state thrown away.
    """
    return step(None, state, action, params)[2]


def info(state: EnvState) -> dict:
    """The info dict of `step` (the keys of `sim.contract.INFO_KEYS`, and the position and heading)."""
    return {
        "truncated": jnp.zeros_like(state.done),  # no time limit: every flight lands or crashes
        "position": jnp.stack([state.x, state.y, state.z]),
        "heading": state.heading,
        "outcome": state.outcome,
        "landing_error": state.landing_error,
    }


# ---------------------------------------------------------------------------------------------
# Observation


def _nearest_zones(x, y, c, s, zones_xyr, passthrough=()):
    """(forward, left, clearance) / OBS_SCALE of the N_ZONE_OBS zones with the least clearance,
    and the values of `passthrough` (a tuple of arrays shaped like x) unchanged.

    Equivalent to a stable argsort of the clearances (ties keep zone order), written as an
    insertion into N_ZONE_OBS sorted slots inside a `fori_loop` over the zones: under `vmap`
    it is elementwise over the batch (a batched sort is slow on CPU), and the loop makes XLA
    materialise the shared terms (c, s, passthrough) once: without it XLA's loop fusion
    recomputes every shared subexpression (cos, sin, sqrt) in each of the outputs. The carry
    is one packed array (c, s, the slots, passthrough), as in `dynamics.path_crash_check`, so
    that an iteration is a few kernels rather than one per carried value.
    Padding zones (radius <= 0) get clearance 2 * OBS_SCALE and zero forward/left.
    """
    L = OBS_SCALE
    n_pass = len(passthrough)

    def body(i, packed):
        c, s = packed[0], packed[1]
        slots = [tuple(packed[2 + 3 * k + m] for m in range(3)) for k in range(N_ZONE_OBS)]
        zx, zy, zr = zones_xyr[i, 0] - x, zones_xyr[i, 1] - y, zones_xyr[i, 2]
        active = zr > 0
        item = (
            jnp.where(active, jnp.sqrt(zx**2 + zy**2) - zr, 2.0 * L),
            jnp.where(active, zx * c + zy * s, 0.0),
            jnp.where(active, -zx * s + zy * c, 0.0),
        )
        new = []
        for slot in slots:  # one bubble pass: stable insertion (an equal clearance goes after)
            swap = item[0] < slot[0]
            new.extend(jnp.where(swap, a, b) for a, b in zip(item, slot))
            item = tuple(jnp.where(swap, b, a) for a, b in zip(item, slot))
        return jnp.stack([c, s, *new, *(packed[2 + 3 * N_ZONE_OBS + k] for k in range(n_pass))])

    one = jnp.ones(jnp.shape(x), jnp.float32)
    empty = [one * jnp.inf, one * 0.0, one * 0.0] * N_ZONE_OBS
    packed = jnp.stack([c * one, s * one, *empty, *(v * one for v in passthrough)])
    packed = jax.lax.fori_loop(0, zones_xyr.shape[0], body, packed)
    c, s = packed[0], packed[1]
    slots = [tuple(packed[2 + 3 * k + m] for m in range(3)) for k in range(N_ZONE_OBS)]
    extra = tuple(packed[2 + 3 * N_ZONE_OBS + k] for k in range(n_pass))
    feats = [v / L for clearance, fwd, left in slots for v in (fwd, left, clearance)]
    return feats, c, s, extra


def observation(state: EnvState, params: EnvParams):
    """The policy's input (OBS_SIZE floats; docs/design.md lists each with its scaling).

    Under a disturbance the wind and sink rate in it are the estimator's (sim/estimator.py),
    never the flight's true ones (`state.disturbance` is not read here)."""
    L = OBS_SCALE
    v = params.vehicle
    if state.estimate is None:
        wind, sink = params.wind, None
    else:
        wind, sink = state.estimate.wind, state.estimate.sink_rate
    c, s = jnp.cos(state.heading), jnp.sin(state.heading)
    dx, dy = params.target[0] - state.x, params.target[1] - state.y
    dist = jnp.sqrt(dx**2 + dy**2)
    mismatch = _mismatch(state.x, state.y, state.z, params, wind, sink)
    zones, c, s, (dist, mismatch) = _nearest_zones(state.x, state.y, c, s, params.zones, (dist, mismatch))
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    glide = mismatch + dist

    a = params.area
    edges = [(state.x - a[0]) / L, (a[1] - state.x) / L, (state.y - a[2]) / L, (a[3] - state.y) / L]
    head = [
        dx / L,
        dy / L,
        fwd / L,
        left / L,
        dist / L,
        jnp.tanh(fwd / FINE_SCALE),
        jnp.tanh(left / FINE_SCALE),
        fwd / jnp.maximum(dist, 1e-3),
        left / jnp.maximum(dist, 1e-3),
        glide / L,
        mismatch / L,
        jnp.tanh(mismatch / FINE_SCALE),
        c,
        s,
        state.prev_action,
        state.turn_rate / v.max_turn_rate,
        wind[0] / v.airspeed,
        wind[1] / v.airspeed,
    ]
    return jnp.stack([jnp.asarray(f, jnp.float32) * jnp.ones_like(state.x) for f in head + zones + edges])
