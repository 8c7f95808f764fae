"""sim_node parameter overrides from a command line (``-p NAME:=VALUE``), checked before a node starts.

The demos (hsv_rom_sim/demo.py, demo_closed_loop.py) take ``-p/--sim-param NAME:=VALUE`` items and
pass each one on to sim_node unchanged (``-p NAME:=VALUE`` after ``--ros-args``).
:func:`parse_sim_params` checks them first against sim_node's table (:data:`sim.config.PARAMETERS`,
with :func:`sim.config.validate_config`) together with the settings the demo gives sim_node itself,
so a typo or a value out of range stops the demo at once with an error naming the item, not a
node's exit code later. A value is read as rcl reads a ``-p`` value: ``true``/``false`` (and
yes/no/on/off) a bool, an integer, a floating-point number (``1e-4`` included), a quoted string,
a YAML list ``[a, b]`` of such, else a string. No ROS here.
"""
from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .config import PARAMETERS, ParameterError, validate_config

__all__ = ["SimParam", "parse_sim_params", "ros_value"]

_TRUE = ("y", "Y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON")
_FALSE = ("n", "N", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF")
_KINDS = {p.name: p.kind for p in PARAMETERS}


@dataclass(frozen=True)
class SimParam:
    """One checked override: its name, its value (as sim_node will declare it) and the item as
    given (``NAME:=VALUE``, passed on to sim_node as is)."""

    name: str
    value: Any
    text: str

    @property
    def ros_args(self) -> list[str]:
        """``["-p", "NAME:=VALUE"]`` for the node's ``--ros-args``."""
        return ["-p", self.text]


def _scalar(s: str) -> Any:
    s = s.strip()
    if len(s) >= 2 and s[0] == s[-1] and s[0] in "'\"":
        return s[1:-1]
    if s in _TRUE:
        return True
    if s in _FALSE:
        return False
    try:
        return int(s)
    except ValueError:
        pass
    try:
        x = float(s)
    except ValueError:
        return s
    return x if math.isfinite(x) or s.lower().lstrip("+-.") in ("inf", "nan") else s


def ros_value(text: str) -> Any:
    """A ``-p`` value as rcl types it (module docstring); ValueError for a malformed list."""
    s = text.strip()
    if s.startswith("["):
        import yaml
        try:
            items = yaml.load(s, Loader=yaml.BaseLoader)      # every scalar a string, typed below
        except yaml.YAMLError as exc:
            raise ValueError(f"not a YAML list ({str(exc).splitlines()[0]})") from None
        if not isinstance(items, list) or any(isinstance(v, (list, dict)) for v in items):
            raise ValueError("expected a flat list [a, b, ...]")
        return [_scalar(v) for v in items]
    return _scalar(s)


def _as_declared(name: str, value: Any) -> Any:
    """An integer for a double (scalar or list element) is that double, as sim_node converts it."""
    kind = _KINDS.get(name)
    num = (int, float)
    if kind == "float" and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if kind == "float_list" and isinstance(value, list) and \
            all(isinstance(v, num) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def parse_sim_params(items: Sequence[str], base: Mapping[str, Any] | None = None,
                     reserved: Mapping[str, str] | None = None,
                     label: str = "--sim-param") -> list[SimParam]:
    """Check ``NAME:=VALUE`` items for sim_node; :class:`ParameterError` names the first bad item.

    ``base``: the parameters the caller gives sim_node itself (checked together with each item:
    the rules between parameters apply); ``reserved``: names the caller sets and refuses, each
    with the reason (e.g. the option to use instead). Later items override earlier ones, as in rcl.
    """
    base, reserved = dict(base or {}), dict(reserved or {})
    known = list(_KINDS)
    given: dict[str, Any] = {}
    init: dict[str, Any] = {}
    out: list[SimParam] = []
    for text in items:
        where = f"{label} {text!r}"
        name, sep, raw = (text if isinstance(text, str) else "").partition(":=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"{where}: expected NAME:=VALUE, e.g. turbulence:=moderate")
        if name in reserved:
            raise ParameterError(f"{where}: {name} is set by this program ({reserved[name]})")
        state = name.startswith("initial_state.") and len(name) > len("initial_state.")
        if name not in _KINDS and not state:
            close = difflib.get_close_matches(name, known, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else " (see config/sim.yaml)"
            raise ParameterError(f"{where}: sim_node has no parameter {name!r}{hint}")
        try:
            value = _as_declared(name, ros_value(raw))
        except ValueError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        trial_given, trial_init = dict(given), dict(init)
        if state:
            trial_init[name.split(".", 1)[1]] = value
        else:
            trial_given[name] = value
        try:
            validate_config({**base, **trial_given, "initial_state": trial_init})
        except ParameterError as exc:
            raise ParameterError(f"{where}: {exc}") from None
        given, init = trial_given, trial_init
        out.append(SimParam(name, value, text))
    return out
