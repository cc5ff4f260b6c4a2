"""The heading against time, as every plot draws it: the case figures (`plots.plot_case`, panel (d)),
the animation and the interactive HTML view (`flight_view`).

A heading is an angle: plotted in degrees in [0, 360), a flight turning through north-east (0 deg,
the +x axis) would jump from 359 to 0 and a plain line would cross the whole plot. `heading_track`
breaks the line there instead: it inserts a gap (NaN) between two steps whose plotted headings
differ by more than 180 deg, so every drawn segment is a real change of heading, and the axis
keeps the compass range 0-360.
"""

from __future__ import annotations

import numpy as np

HEADING_AXIS_LABEL = "heading (deg CCW from +x, 0-360; broken at the wrap)"
WRAP_DEG = 180.0


def heading_track(t, heading_rad) -> tuple[np.ndarray, np.ndarray]:
    """(t, heading_deg) to plot: degrees in [0, 360), with a NaN heading inserted where it wraps.

    A break's time is the midpoint of its two steps, so `t` stays increasing (an animation can cut
    the track at a time with `searchsorted`); only the heading is NaN there, which matplotlib and
    the HTML view both draw as a gap."""
    t = np.asarray(t, float)
    deg = np.degrees(np.asarray(heading_rad, float)) % 360.0
    if t.shape != deg.shape:
        raise ValueError(f"t and heading differ in shape: {t.shape} and {deg.shape}")
    jumps = np.flatnonzero(np.abs(np.diff(deg)) > WRAP_DEG)
    mid = 0.5 * (t[jumps] + t[jumps + 1])
    return np.insert(t, jumps + 1, mid), np.insert(deg, jumps + 1, np.nan)
