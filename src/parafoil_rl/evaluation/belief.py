"""What the vehicle believes, and how far the truth can be from it: the robust shield's inputs.

Under a disturbance (sim/disturbance.py) the simulator's state holds the hidden truth: the
flight's wind bias, gust and vehicle errors. The shield must not read them. It reads only

- the measured position, altitude, heading, turn rate and time (the state's own fields),
- the estimator's wind, sink rate and yaw-rate bias (`state.estimate`, sim/estimator.py),
- the scenario, and the disturbance *model* (its standard deviations: what a user declares
  about the air they fly in, not this flight's draw).

`believe` turns a disturbed state into the nominal model's state and parameters under that
belief: the estimated wind held constant, the nominal vehicle with the estimated yaw-rate bias,
and the slowest sink rate the disturbance model allows (so a predicted flight never ends
before the true one can). `margin` bounds how far the true ground track can lie from the
believed one `tau` seconds ahead; the shield inflates every zone and shrinks the area by it
(docs/shield.md, "Under a disturbance"). Every number in it comes from the disturbance
model and the estimator's filter constant:

    per-axis standard deviation of the position error after tau seconds, decided at time t:
    sigma(t, tau)^2 = (tau sigma_est(t) + sigma_gust(tau))^2          wind (estimate + gust change)
                      + (2 tau sigma_v v)^2                            airspeed error
                      + (sigma_yaw(t) v tau^2 / 2)^2                   yaw-rate bias not yet learned
    margin = k sigma + shear term + lag term

- sigma_est(t)^2 = (sigma_bias e^{-t/T_f})^2 + sigma_g^2 T_f / (T_f + T_g): the estimator's error.
  The bias is learned at the filter's rate (its initial error is the whole bias); the gust
  passes the first-order filter, whose error on a Gauss-Markov process of correlation time
  T_g has the variance sigma_g^2 T_f / (T_f + T_g) (tests/evaluation/test_belief.py measures it).
- sigma_gust(tau): the standard deviation of the integral over tau of the gust's change from
  now, g(t + s) - g(t), for the Gauss-Markov gust, in closed form.
- The airspeed error: a wind estimate absorbs it along the heading of the last seconds; over a
  turn the difference is at most twice the error.
- sigma_yaw(t) = sigma_b e^{-t/T_f}: the yaw-rate bias still unlearned, turned into a drift.
- k = sqrt(-2 ln p) is the radius of an isotropic 2-D Gaussian that holds all but p of it:
  `CONFIDENCE` (p = 0.5, k = 1.18) by default, picked on validation starts (docs/shield.md).
- Shear (the mean wind scaled by (z / z0)^shear): the estimate lags the change with altitude;
  bounded by the estimated wind's magnitude times the change of the shear factor down to where
  the flight is tau seconds later. Lag (an actuator lag the planner does not model): the heading
  can trail a reversal by at most 2 omega_max lag, a cross-track drift of v 2 omega_max lag tau.

Every level of a domain-randomized disturbance is covered by its highest level.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp

from parafoil_rl.sim import disturbance as disturbance_model
from parafoil_rl.sim import env, estimator

# p: the share of a 2-D Gaussian error the tube may leave out (picked on validation starts: docs/shield.md)
CONFIDENCE = 0.5


class Uncertainty(NamedTuple):
    """The disturbance model's bounds, as arrays (one set for a scenario; see the module docstring)."""

    bias_std: jax.Array  # m/s per axis, the wind bias before it is learned
    gust_std: jax.Array  # m/s per axis
    gust_time_constant: jax.Array  # s (0: no gust)
    airspeed_std: jax.Array  # m/s
    yaw_std: jax.Array  # rad/s
    shear: jax.Array  # the shear exponent
    shear_altitude: jax.Array  # m
    lag: jax.Array  # s
    k: jax.Array  # the tube's radius in standard deviations


class Tube(NamedTuple):
    """One decision's tube: `margin` tabulated every `spacing` seconds from the decision on
    (computed once per decision; `margin_at` reads it)."""

    t0: jax.Array  # s, the flight time of the decision
    spacing: jax.Array  # s between entries
    table: jax.Array  # (n,) m, margin(i * spacing), non-decreasing


def k_for(confidence: float) -> float:
    """The radius, in per-axis standard deviations, that holds all but `confidence` of an isotropic 2-D Gaussian."""
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")
    return math.sqrt(-2.0 * math.log(confidence))


def uncertainty_for(params: env.EnvParams, confidence: float = CONFIDENCE) -> Uncertainty:
    """The bounds of `params.disturbance` (needs it set) at its highest level."""
    dp = params.disturbance
    if dp is None:
        raise ValueError("no disturbance: the shield needs no tube")
    level = dp.level_high
    f = jnp.float32
    return Uncertainty(
        bias_std=f(level * dp.wind_bias_std),
        gust_std=f(level * dp.gust_std),
        gust_time_constant=f(dp.gust_time_constant),
        airspeed_std=f(level * dp.airspeed_rel_std * params.vehicle.airspeed),
        yaw_std=f(level * dp.yaw_rate_bias_std),
        shear=f(level * dp.shear),
        shear_altitude=f(dp.shear_altitude),
        lag=f(level * dp.actuator_lag),
        k=f(k_for(confidence)),
    )


def gust_drift_std(gust_std, time_constant, tau):
    """Std of the integral over [0, tau] of g(s) - g(0) for a stationary Gauss-Markov gust
    (std sigma, correlation time T): sigma^2 (2 T^2 (u - 1 + e^-u) + tau^2 - 2 tau T (1 - e^-u)), u = tau / T."""
    t = jnp.maximum(time_constant, 1e-6)
    u = tau / t
    em1 = -jnp.expm1(-u)  # 1 - e^-u, accurate for small u
    var = 2.0 * t * t * (u - em1) + tau * tau - 2.0 * tau * t * em1
    return jnp.where(time_constant > 0, gust_std * jnp.sqrt(jnp.maximum(var, 0.0)), 0.0)


def estimate_error_std(b: Uncertainty, t):
    """Per-axis std of the estimator's wind error at flight time t (module docstring)."""
    tf = estimator.TIME_CONSTANT
    tg = jnp.maximum(b.gust_time_constant, 1e-6)
    bias = b.bias_std * jnp.exp(-t / tf)
    gust = jnp.where(b.gust_time_constant > 0, b.gust_std**2 * tf / (tf + tg), 0.0)
    return jnp.sqrt(bias * bias + gust)


def margin(b: Uncertainty, t0, z0, tau, params: env.EnvParams):
    """The tube's radius (m) `tau` seconds after a decision at flight time `t0` and altitude `z0`
    (module docstring), under the believed `params` (their wind and sink rate)."""
    v = params.vehicle
    tau = jnp.maximum(tau, 0.0)
    wind = tau * estimate_error_std(b, t0) + gust_drift_std(b.gust_std, b.gust_time_constant, tau)
    air = 2.0 * tau * b.airspeed_std
    yaw = b.yaw_std * jnp.exp(-t0 / estimator.TIME_CONSTANT) * v.airspeed * tau * tau / 2.0
    sigma = jnp.sqrt(wind * wind + air * air + yaw * yaw)
    factor = lambda h: jnp.power(jnp.maximum(h, 1e-3) / b.shear_altitude, b.shear)  # noqa: E731
    z = z0 - v.sink_rate * tau
    shear = jnp.sqrt(jnp.sum(params.wind**2)) * jnp.abs(1.0 - factor(z) / factor(z0)) * tau
    shear = jnp.where(b.shear > 0, shear, 0.0)
    lag = v.airspeed * 2.0 * v.max_turn_rate * b.lag * tau
    return b.k * sigma + shear + lag


def tube_for(state: env.EnvState, params: env.EnvParams, bounds: Uncertainty, horizon: int, substeps: int) -> Tube:
    """The tube of a decision taken at `state` under the believed `params`: `margin` every
    dt / `substeps` over `horizon` steps."""
    spacing = params.vehicle.dt / substeps
    taus = jnp.arange(horizon * substeps + 1, dtype=jnp.float32) * spacing
    table = margin(bounds, state.time, state.z, taus, params)
    return Tube(t0=state.time, spacing=spacing, table=jax.lax.cummax(table))


def margin_at(tube: Tube, tau):
    """The tabulated margin at `tau` (any shape) s after the decision, rounded up to the next
    entry (the margin never decreases, so this bounds it); the last entry past the table."""
    i = jnp.ceil(tau / tube.spacing - 1e-3).astype(jnp.int32)
    return tube.table[jnp.clip(i, 0, tube.table.shape[0] - 1)]


def believe(state: env.EnvState, params: env.EnvParams) -> tuple[env.EnvState, env.EnvParams]:
    """The state and parameters the shield plans with, for one disturbed vehicle (its `estimate`
    set): the measured fields of `state`, no hidden truth; the nominal model with the estimated
    wind and yaw-rate bias and the slowest sink rate of the disturbance model."""
    est = state.estimate
    dp = params.disturbance  # disturbance_model.slowest_sink_scale, traced
    slow = jnp.maximum(1.0 - disturbance_model.TRUNCATE * dp.level_high * dp.sink_rate_rel_std, 0.05)
    vehicle = params.vehicle._replace(sink_rate=params.vehicle.sink_rate * slow, yaw_rate_bias=est.yaw_rate_bias)
    believed = params._replace(disturbance=None, wind=est.wind, vehicle=vehicle)
    return state._replace(disturbance=None, estimate=None), believed


def inflated(params: env.EnvParams, m) -> env.EnvParams:
    """`params` with every zone's radius grown by `m` (m) and the area shrunk by `m` on every side."""
    z = params.zones
    zones = z.at[:, 2].set(jnp.where(z[:, 2] > 0, z[:, 2] + m, z[:, 2]))
    a = params.area
    area = jnp.stack([a[0] + m, a[1] - m, a[2] + m, a[3] - m])
    return params._replace(zones=zones, area=area)


def tube_exits(
    r, params: env.EnvParams, confidence: float = CONFIDENCE, horizon: int = 17, samples: int = 2000, seed=0
):
    """How often the true flight leaves the tube: from `samples` decisions drawn (seeded) among
    the flights of rollout `r` (numpy, flown under `params.disturbance`) with at least `horizon`
    steps left, the believed model flies the actions the flight flew; returns (share of the
    decisions whose true track left the tube within `horizon` steps, the share per look-ahead
    step (horizon,), the number of decisions)."""
    import numpy as np

    alive = np.asarray(r.alive)
    t_idx, f_idx = np.nonzero(alive[: alive.shape[0] - horizon] & alive[horizon:])
    pick = np.random.default_rng(seed).permutation(t_idx.size)[:samples]
    t_idx, f_idx = t_idx[pick], f_idx[pick]
    states = jax.tree_util.tree_map(lambda a: np.asarray(a)[t_idx, f_idx], r.states)
    acts = np.stack([np.asarray(r.actions)[t_idx + j, f_idx] for j in range(horizon)], axis=1)
    true_xy = np.stack(
        [
            np.stack([np.asarray(r.states.x)[t_idx + j, f_idx], np.asarray(r.states.y)[t_idx + j, f_idx]], -1)
            for j in range(1, horizon + 1)
        ],
        axis=1,
    )
    bounds = uncertainty_for(params, confidence)

    def one(state, actions):
        s, q = believe(state, params)
        tube = tube_for(s, q, bounds, horizon, 1)
        nominal = q._replace(zones=q.zones.at[:, 2].set(-1.0), area=jnp.asarray([-1e9, 1e9, -1e9, 1e9]))  # no crash

        def body(st, a):
            nxt = env.next_state(st, a, nominal)
            return nxt, jnp.stack([nxt.x, nxt.y])

        _, xy = jax.lax.scan(body, s, actions)
        return xy, tube.table[1 : horizon + 1]

    xy, m = jax.jit(jax.vmap(one))(states, jnp.asarray(acts))
    err = np.linalg.norm(np.asarray(xy) - true_xy, axis=-1)
    out = err > np.asarray(m)
    return float(out.any(axis=1).mean()), out.mean(axis=0), int(len(t_idx))
