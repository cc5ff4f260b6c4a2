"""The 4-DOF parafoil model of Yu, Sun & Sun (2022), eq. 1, as pure JAX functions.

    x' = v_xy cos(phi) + w_x,   y' = v_xy sin(phi) + w_y,   z' = -v_z,   phi' = omega + u

The turn rate is held constant over a step, so the air-relative path is a circular arc and
the step can be integrated exactly (docs/model.md, "Vehicle"). Wind adds a straight drift on top.
Everything here works under `jit` and `vmap`: no Python branching on traced values.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


class VehicleParams(NamedTuple):
    """Vehicle constants (docs/model.md, "Vehicle"; SI units, rates in rad/s). Fields are floats or 0-d arrays, so the tuple is a pytree."""

    airspeed: float = 7.5  # horizontal airspeed v_xy, m/s
    sink_rate: float = 3.7  # v_z, m/s
    max_turn_rate: float = 7.5 / 20.0  # omega_max = v_xy / R_min, rad/s
    yaw_rate_bias: float = 0.0  # omega in eq. 1, rad/s (robustness option)
    actuator_lag: float = 0.0  # first-order lag time constant of the turn rate, s (0 = none)
    dt: float = 1.0  # decision period, s


def arc_displacement(phi, turn_rate, duration, airspeed):
    """Air-relative displacement (dx, dy) of a constant-turn-rate arc, and the final heading.

    The chord of an arc of angle theta = turn_rate * duration has length
    v * duration * sinc(theta / 2) and points along phi + theta / 2. Written with jnp.sinc
    this is exact and smooth at turn_rate = 0 (straight flight), with no division by zero.
    """
    theta = turn_rate * duration
    chord = airspeed * duration * jnp.sinc(theta / (2.0 * jnp.pi))  # jnp.sinc(x) = sin(pi x)/(pi x)
    mid = phi + 0.5 * theta
    return chord * jnp.cos(mid), chord * jnp.sin(mid), phi + theta


def applied_turn_rate(action, previous_rate, duration, vehicle: VehicleParams):
    """Turn rate flown during a step for a normalised action in [-1, 1].

    Without lag the command `action * omega_max` is flown at once. With a lag time constant
    tau > 0 the rate moves toward the command by the exact first-order factor
    1 - exp(-duration / tau) and is held over the step (zero-order hold of the lagged rate).
    """
    command = jnp.clip(action, -1.0, 1.0) * vehicle.max_turn_rate
    lag = jnp.asarray(vehicle.actuator_lag, dtype=jnp.float32)
    alpha = jnp.where(lag > 0.0, -jnp.expm1(-duration / jnp.maximum(lag, 1e-6)), 1.0)
    return previous_rate + alpha * (command - previous_rate)


def step_duration(z, vehicle: VehicleParams):
    """Length of the next step: dt, or less when the parafoil reaches z = 0 within it (the landing cut)."""
    return jnp.clip(z / vehicle.sink_rate, 0.0, vehicle.dt)


def propagate(x, y, z, phi, control_rate, duration, wind, vehicle: VehicleParams):
    """Fly `duration` seconds at constant control turn rate (plus the yaw bias) and wind drift."""
    rate = control_rate + vehicle.yaw_rate_bias
    dx, dy, phi_next = arc_displacement(phi, rate, duration, vehicle.airspeed)
    return (
        x + dx + wind[0] * duration,
        y + dy + wind[1] * duration,
        z - vehicle.sink_rate * duration,
        phi_next,
    )


def path_points(x, y, phi, control_rate, duration, wind, vehicle: VehicleParams, n_sub: int):
    """`n_sub + 1` exact points along the ground path of one step, start and end included.

    The crash check tests the chords between consecutive points. With n_sub = 8 and dt = 1 s a
    sub-arc is 0.94 m long; at the 20 m minimum radius its chord departs from the arc by at most
    s^2 / (8 R) = 5.5 mm, so a zone is missed only if the path grazes it by less than that.
    """
    frac = jnp.linspace(0.0, 1.0, n_sub + 1)
    rate = control_rate + vehicle.yaw_rate_bias
    dx, dy, _ = arc_displacement(phi, rate, frac * duration, vehicle.airspeed)
    px = x + dx + wind[0] * frac * duration
    py = y + dy + wind[1] * frac * duration
    return jnp.stack([px, py], axis=-1)


def segments_hit_circles(points, centres, radii):
    """Whether any chord between consecutive `points` (n+1, 2) comes inside any circle.

    Exact point-to-segment distance, so a chord that clips a zone between its end points
    counts. Circles with radius <= 0 are padding and never hit.
    """
    a = points[:-1, None, :]  # (n, 1, 2)
    b = points[1:, None, :]
    c = centres[None, :, :]  # (1, Z, 2)
    ab = b - a
    denom = jnp.maximum(jnp.sum(ab * ab, axis=-1), 1e-12)
    s = jnp.clip(jnp.sum((c - a) * ab, axis=-1) / denom, 0.0, 1.0)
    closest = a + s[..., None] * ab
    dist2 = jnp.sum((closest - c) ** 2, axis=-1)  # (n, Z)
    hit = (dist2 < radii[None, :] ** 2) & (radii[None, :] > 0.0)
    return jnp.any(hit)


def points_leave_area(points, area):
    """Whether any point lies outside the rectangle area = (x_min, x_max, y_min, y_max).

    The rectangle is convex, so a chord between two inside points stays inside; only the
    arc's bulge past its chord (<= 5.5 mm, see `path_points`) is not seen.
    """
    x, y = points[:, 0], points[:, 1]
    return jnp.any((x < area[0]) | (x > area[1]) | (y < area[2]) | (y > area[3]))


def path_crash_check(x, y, phi, control_rate, duration, wind, vehicle: VehicleParams, zones, area, n_sub: int):
    """(hit_zone, left_area) for the ground path of one step: the same test as
    `segments_hit_circles(path_points(...))` and `points_leave_area(path_points(...))`, written
    for speed.

    The `n_sub + 1` points are generated by rotation recurrences (one sin/cos pair and one sinc
    per step instead of one per point): with alpha = rate * duration / (2 n_sub), point k lies
    at chord v * (duration / n_sub) * sin(k alpha) / alpha along phi + k alpha, and
    sin(k alpha) / alpha = U_k(cos alpha) * sinc(alpha), U_k the Chebyshev polynomials of the
    second kind. The points are walked in a `fori_loop` whose carry XLA must materialise, so
    the shared sin/cos terms are computed once (unrolled, XLA's fusion recomputes them in every
    consumer). The carry is packed into one array of 8 values, flags as 0/1: XLA then emits each
    iteration as a handful of kernels instead of one per carried value (about 40), and at 1000
    envs launching a kernel costs more than its arithmetic. The zones are unrolled (static
    count), so under `vmap` every operation is elementwise over the batch. `zones` is (Z, 3)
    x, y, radius (radius <= 0 is padding); `area` is (4,).
    """
    rate = control_rate + vehicle.yaw_rate_bias
    alpha = rate * duration / (2.0 * n_sub)
    ca, sa = jnp.cos(alpha), jnp.sin(alpha)
    step_len = vehicle.airspeed * duration / n_sub * jnp.sinc(alpha / jnp.pi)
    dxw, dyw = wind[0] * duration / n_sub, wind[1] * duration / n_sub
    n_zones = zones.shape[0]

    def outside(px, py):
        return (px < area[0]) | (px > area[1]) | (py < area[2]) | (py > area[3])

    def body(k, packed):
        ex, ey, u_prev, u, ax, ay, hit, left = (packed[i] for i in range(8))
        ex, ey = ex * ca - ey * sa, ex * sa + ey * ca  # direction phi + k alpha
        kf = (k + 1).astype(ca.dtype)
        bx = x + step_len * u * ex + dxw * kf
        by = y + step_len * u * ey + dyw * kf
        abx, aby = bx - ax, by - ay
        inv = 1.0 / jnp.maximum(abx * abx + aby * aby, 1e-12)
        for j in range(n_zones):
            cax, cay = zones[j, 0] - ax, zones[j, 1] - ay
            s = jnp.clip((cax * abx + cay * aby) * inv, 0.0, 1.0)
            qx, qy = cax - s * abx, cay - s * aby
            r = zones[j, 2]
            hit = jnp.maximum(hit, ((qx * qx + qy * qy < r * r) & (r > 0.0)).astype(ca.dtype))
        left = jnp.maximum(left, outside(bx, by).astype(ca.dtype))
        return jnp.stack([ex, ey, u, 2.0 * ca * u - u_prev, bx, by, hit, left])

    one = jnp.ones_like(ca)
    x = x * one
    y = y * one
    packed = jnp.stack(
        [jnp.cos(phi) * one, jnp.sin(phi) * one, 0.0 * one, one, x, y, 0.0 * one, outside(x, y).astype(ca.dtype)]
    )
    packed = jax.lax.fori_loop(0, n_sub, body, packed)
    return packed[6] > 0.5, packed[7] > 0.5
