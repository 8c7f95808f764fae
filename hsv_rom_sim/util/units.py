"""Angle units: SI (radians) inside the package, degrees only at the user boundary."""
from __future__ import annotations

import math

__all__ = ["DEG", "RAD2DEG", "USER_UNITS"]

#: One degree in radians (multiply a degree value by DEG).
DEG = math.pi / 180.0
#: One radian in degrees.
RAD2DEG = 180.0 / math.pi

#: Units a user may write at the file boundary, mapped to (SI unit, factor to SI).
USER_UNITS: dict[str, tuple[str, float]] = {
    "deg": ("rad", DEG),
    "deg/s": ("rad/s", DEG),
    "deg/s^2": ("rad/s^2", DEG),
    "km": ("m", 1000.0),
    "cm": ("m", 0.01),
    "mm": ("m", 0.001),
}
