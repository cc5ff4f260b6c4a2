"""The rewards: the paper's (Section 4.2, eqs. 15-23) and our precision reward.

The paper's reward (`reward.kind = "paper"`), as we read it:

Step reward    r_t = r_d + 0.5 r_u
  r_u = 1 - |a_t| - |a_t - a_{t-1}|
  r_d = 2                      if d_t < 1 and d_{t+1} < 1
        0.1 (d_t - d_{t+1})    otherwise          <- departure: the paper prints d_{t+1} - d_t
  d_t = | z_t / v_z * speed - D_t |   (remaining glide distance minus distance to go)
Terminal       r_f = (K - D_f)/2, /4, /6 for D_f <= 5, 20, 50 m; M beyond 50 m
Crash          M (no-fly zone entered or area left anywhere along the step's path)

The precision reward (`reward.kind = "precision"`, the default) keeps the step reward and the
crash penalty, and changes two things (docs/design.md, "The precision reward", has the evidence):
  r_f = max(K/2 - K/100 D_f, M) + W exp(-D_f / s)      no tiers: falls strictly down to 0 m,
                                                        by W/s + K/100 per metre at the target
  + F = gamma Phi(s') - Phi(s) per step, Phi = -w_c sum_i relu(1 - c_i / m)^2 over the clearances
        c_i to every zone and edge, Phi = 0 at a terminal state: potential-based (Ng et al. 1999),
        so it changes no optimal policy, only how soon the learner sees a zone coming.
"""

from __future__ import annotations

import jax.numpy as jnp


def glide_speed(x, y, target, wind, airspeed, wind_aware):
    """Speed used to turn remaining flight time into remaining glide distance.

    The paper uses the airspeed v_xy. The wind-aware option uses the ground speed achieved
    when heading straight for the target: sqrt(v^2 - w_perp^2) + w_par.
    """
    return _glide_speed(x, y, target, distance_to_target(x, y, target), wind, airspeed, wind_aware)


def _glide_speed(x, y, target, dist, wind, airspeed, wind_aware):
    # written per component, not on stacked (x, y) pairs: under `vmap` a stack of two values
    # makes XLA recompute its producers (the step's sin and cos) in a fusion of their own
    rx, ry = target[..., 0] - x, target[..., 1] - y
    ux, uy = rx / jnp.maximum(dist, 1e-6), ry / jnp.maximum(dist, 1e-6)
    wx, wy = wind[..., 0], wind[..., 1]
    w_par = wx * ux + wy * uy
    w_perp2 = jnp.maximum(wx**2 + wy**2 - w_par**2, 0.0)
    ground = jnp.sqrt(jnp.maximum(airspeed**2 - w_perp2, 0.0)) + w_par
    return jnp.where(wind_aware, jnp.maximum(ground, 0.0), airspeed)


def distance_to_target(x, y, target):
    return jnp.sqrt((x - target[..., 0]) ** 2 + (y - target[..., 1]) ** 2)


def glide_mismatch(x, y, z, target, wind, airspeed, sink_rate, wind_aware):
    """Signed mismatch z / v_z * speed - D (positive: spare altitude to burn). The reward's d is its magnitude."""
    dist = distance_to_target(x, y, target)
    speed = _glide_speed(x, y, target, dist, wind, airspeed, wind_aware)
    return z / sink_rate * speed - dist


def shaping_reward(d_now, d_next, action, prev_action):
    """r_t = r_d + 0.5 r_u, with the sign of r_d of docs/model.md ("Reward")."""
    r_d = jnp.where((d_now < 1.0) & (d_next < 1.0), 2.0, 0.1 * (d_now - d_next))
    r_u = 1.0 - jnp.abs(action) - jnp.abs(action - prev_action)
    return r_d + 0.5 * r_u


def terminal_reward(landing_error, K, M):
    """Eq. 21: tiers at 5, 20 and 50 m; M for a landing further than 50 m."""
    return jnp.where(
        landing_error <= 5.0,
        (K - landing_error) / 2.0,
        jnp.where(
            landing_error <= 20.0,
            (K - landing_error) / 4.0,
            jnp.where(landing_error <= 50.0, (K - landing_error) / 6.0, M),
        ),
    )


def precision_terminal_reward(landing_error, K, M, scale, weight):
    """The precision reward's landing term: a line from K/2 at 0 m falling by K/100 per metre,
    floored at M, plus a peak `weight * exp(-D / scale)`. Continuous, strictly falling to 0 m."""
    line = jnp.maximum(K / 2.0 - K / 100.0 * landing_error, M)
    return line + weight * jnp.exp(-landing_error / scale)


def clearance_potential(clearances, margin, weight):
    """Phi = -weight * sum relu(1 - c / margin)^2 over the clearances c (m), a list of arrays
    (`env.clearance_terms`). Summed left to right, term by term: the order of `jnp.sum` over
    them stacked, without its reduction (equal to float32 rounding: XLA's fused multiply-adds
    depend on how it groups the operations)."""
    total = None
    for c in clearances:
        short = jnp.maximum(1.0 - c / margin, 0.0) ** 2
        total = short if total is None else total + short
    return -weight * total
