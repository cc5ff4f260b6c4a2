"""The planner's observation in numpy alone: copy this one file next to an exported ONNX planner.

It needs only numpy and the standard library (no JAX, no parafoil_rl), so a flight computer can
build the network's input from its navigation state and the metadata that `parafoil-rl export`
writes into the ONNX file (its `metadata_props`, keys prefixed `parafoil_rl.`; docs/design.md,
"ONNX export"):

    import numpy as np
    import onnxruntime as ort
    import observation_numpy as obsnp

    sess = ort.InferenceSession("planner.onnx")
    meta = obsnp.parse_metadata(sess.get_modelmeta().custom_metadata_map)
    obs = obsnp.observation(x, y, z, heading, prev_action, turn_rate, meta)  # (34,) float32
    action = float(np.clip(sess.run(["action"], {"observation": obs[None]})[0][0], -1.0, 1.0))
    turn_rate_command = action * meta["max_turn_rate"]

It reproduces `parafoil_rl.sim.env.observation` of observation version `OBS_VERSION` (checked
against it in tests/policy/test_observation_numpy.py), computed in float64 and returned as
float32. Positions in metres in the scenario's frame (x east, y north, z above the landing
ground), the heading in rad counter-clockwise from +x, `prev_action` the last action flown
(clipped to [-1, 1]; 0 at the start) and `turn_rate` the control turn rate flown over the last
step (rad/s: `prev_action * max_turn_rate`, lagged where the actuator lags; 0 at the start). With
a wind and sink-rate estimator (the simulator's is sim/estimator.py) pass its `wind` (2,) and
`sink_rate`; without, the scenario's wind and the nominal sink rate are used, as in training.
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np

OBS_VERSION = 1  # the observation this file computes (parafoil_rl.sim.env.OBS_VERSION)
PREFIX = "parafoil_rl."  # the prefix of every metadata key written by parafoil-rl export
MIN_UNIT_DISTANCE = 1e-6  # m; the floor of D in the unit vector to the target (wind-aware speed)
MIN_BEARING_DISTANCE = 1e-3  # m; the floor of D in target_bearing_cos / _sin

INT_KEYS = ("observation_version", "n_zone_obs", "obs_size")
FLOAT_KEYS = ("obs_scale", "fine_scale", "airspeed", "sink_rate", "max_turn_rate")
JSON_KEYS = ("target", "area", "wind", "zones", "scenario_json")
NEEDED = INT_KEYS[:2] + FLOAT_KEYS + JSON_KEYS[:4] + ("wind_aware", "observation_names")


def observation_names(n_zone_obs: int) -> list[str]:
    """The names of the observation's components, in order (parafoil_rl.sim.env.OBS_NAMES)."""
    head = (
        "target_dx target_dy target_forward target_left target_distance target_forward_fine target_left_fine "
        "target_bearing_cos target_bearing_sin glide_distance glide_mismatch glide_mismatch_fine heading_cos "
        "heading_sin previous_action turn_rate wind_x wind_y"
    ).split()
    zones = [f"zone{i}_{k}" for i in range(n_zone_obs) for k in ("forward", "left", "clearance")]
    return head + zones + ["edge_west", "edge_east", "edge_south", "edge_north"]


def parse_metadata(props: Mapping[str, str]) -> dict:
    """The `parafoil_rl.` entries of an ONNX file's metadata (a key -> string mapping, e.g.
    onnxruntime's `sess.get_modelmeta().custom_metadata_map`), prefix dropped, values typed:
    ints, floats, `wind_aware` a bool, `observation_names` a list, `target`, `area`, `wind`,
    `zones` ([[x, y, radius], ...]) and `scenario_json` (the whole scenario) parsed from JSON."""
    meta: dict = {}
    for key, text in props.items():
        if not key.startswith(PREFIX):
            continue
        name = key[len(PREFIX) :]
        if name in INT_KEYS:
            meta[name] = int(text)
        elif name in FLOAT_KEYS:
            meta[name] = float(text)
        elif name in JSON_KEYS:
            meta[name] = json.loads(text)
        elif name == "wind_aware":
            if text not in ("true", "false"):
                raise ValueError(f"metadata {key} must be 'true' or 'false', got {text!r}")
            meta[name] = text == "true"
        elif name == "observation_names":
            meta[name] = text.split(",")
        else:
            meta[name] = text
    missing = [k for k in NEEDED if k not in meta]
    if missing:
        raise ValueError(
            f"not a parafoil-rl planner's metadata (missing {', '.join(PREFIX + k for k in missing)}); "
            "export it again with parafoil-rl export"
        )
    return meta


def check_metadata(meta: Mapping) -> None:
    """Raise ValueError unless `meta` describes the observation this file computes."""
    version = meta["observation_version"]
    if version != OBS_VERSION:
        raise ValueError(
            f"the planner needs observation version {version}; this observation_numpy.py computes "
            f"version {OBS_VERSION}: take the file from the parafoil-rl that exported the planner"
        )
    if list(meta["observation_names"]) != observation_names(int(meta["n_zone_obs"])):
        raise ValueError("the metadata's observation_names are not those of this observation version")


def glide_speed(dx, dy, dist, wind_x, wind_y, airspeed: float, wind_aware: bool, xp=np):
    """The speed that turns the remaining flight time into glide distance: the airspeed, or
    (wind-aware) the ground speed when heading straight for the target, sqrt(v^2 - w_perp^2) + w_par
    floored at 0. `xp`: the array module (numpy; jax.numpy for policy/observation_graph.py)."""
    if not wind_aware:
        return xp.zeros_like(dist) + airspeed
    floor = xp.maximum(dist, MIN_UNIT_DISTANCE)
    w_par = wind_x * (dx / floor) + wind_y * (dy / floor)
    w_perp2 = xp.maximum(wind_x**2 + wind_y**2 - w_par**2, 0.0)
    return xp.maximum(xp.sqrt(xp.maximum(airspeed**2 - w_perp2, 0.0)) + w_par, 0.0)


def target_and_motion(x, y, z, heading, prev_action, turn_rate, wind_x, wind_y, sink, meta: Mapping, xp=np) -> list:
    """The observation's first 18 components (target, glide, heading, control, wind), from the
    state and the metadata; `xp` the array module, as in `glide_speed`. Also returns (cos, sin)
    of the heading for the zone features."""
    scale, fine, airspeed = float(meta["obs_scale"]), float(meta["fine_scale"]), float(meta["airspeed"])
    c, s = xp.cos(heading), xp.sin(heading)
    dx, dy = float(meta["target"][0]) - x, float(meta["target"][1]) - y
    dist = xp.sqrt(dx**2 + dy**2)
    speed = glide_speed(dx, dy, dist, wind_x, wind_y, airspeed, bool(meta["wind_aware"]), xp)
    mismatch = z / sink * speed - dist
    fwd, left = dx * c + dy * s, -dx * s + dy * c
    bearing = xp.maximum(dist, MIN_BEARING_DISTANCE)
    head = [
        dx / scale,
        dy / scale,
        fwd / scale,
        left / scale,
        dist / scale,
        xp.tanh(fwd / fine),
        xp.tanh(left / fine),
        fwd / bearing,
        left / bearing,
        (mismatch + dist) / scale,
        mismatch / scale,
        xp.tanh(mismatch / fine),
        c,
        s,
        prev_action,
        turn_rate / float(meta["max_turn_rate"]),
        wind_x / airspeed,
        wind_y / airspeed,
    ]
    return head, (c, s)


def edges(x, y, meta: Mapping) -> list:
    """The last 4 components: the distances to the west, east, south and north edges / scale."""
    scale = float(meta["obs_scale"])
    x0, x1, y0, y1 = (float(v) for v in meta["area"])
    return [(x - x0) / scale, (x1 - x) / scale, (y - y0) / scale, (y1 - y) / scale]


def nearest_zones(x, y, c, s, zones, n_zone_obs: int, scale: float) -> list:
    """(forward, left, clearance) / scale of the `n_zone_obs` zones of least clearance, nearest
    first (a stable sort: equal clearances keep the zones' order). A zone of radius <= 0 is
    padding, and so are the slots beyond the zones: clearance 2 * scale, forward and left 0."""
    zones = np.asarray(zones, np.float64).reshape(-1, 3)
    pad = max(n_zone_obs - len(zones), 0)
    zones = np.concatenate([zones, np.tile([0.0, 0.0, -1.0], (pad, 1))])
    zx, zy, zr = zones[:, 0] - x[..., None], zones[:, 1] - y[..., None], zones[:, 2]
    active = zr > 0
    clearance = np.where(active, np.sqrt(zx**2 + zy**2) - zr, 2.0 * scale)
    fwd = np.where(active, zx * c[..., None] + zy * s[..., None], 0.0)
    left = np.where(active, -zx * s[..., None] + zy * c[..., None], 0.0)
    order = np.argsort(clearance, axis=-1, kind="stable")[..., :n_zone_obs]
    picked = [np.take_along_axis(v, order, axis=-1) / scale for v in (fwd, left, clearance)]
    return [picked[k][..., i] for i in range(n_zone_obs) for k in range(3)]


def observation(x, y, z, heading, prev_action, turn_rate, meta: Mapping, wind=None, sink_rate=None) -> np.ndarray:
    """The planner's input for a state: float32 of shape (..., obs_size) for states of shape (...).

    `meta` is `parse_metadata`'s dict (or `parafoil_rl.policy.onnx.read_metadata`'s). `wind`
    (shape (2,) or (..., 2), m/s) and `sink_rate` (m/s) are an estimator's belief; None: the
    scenario's wind and the nominal sink rate (module docstring)."""
    check_metadata(meta)
    x, y, z, heading, prev_action, turn_rate = np.broadcast_arrays(
        *(np.asarray(v, np.float64) for v in (x, y, z, heading, prev_action, turn_rate))
    )
    wind = np.broadcast_to(np.asarray(meta["wind"] if wind is None else wind, np.float64), x.shape + (2,))
    sink = np.asarray(meta["sink_rate"] if sink_rate is None else sink_rate, np.float64)
    head, (c, s) = target_and_motion(x, y, z, heading, prev_action, turn_rate, wind[..., 0], wind[..., 1], sink, meta)
    zones = nearest_zones(x, y, c, s, meta["zones"], int(meta["n_zone_obs"]), float(meta["obs_scale"]))
    edges_ = edges(x, y, meta)
    return np.stack([np.broadcast_to(f, x.shape) for f in head + zones + edges_], axis=-1).astype(np.float32)
