"""IC3X-like flexible hypersonic reference plant (paper section III.C; docs/plant-model.md).

The plant's names load on first use (PEP 562): a model file's exact part (``rigid.py``, what
sim_node and its stepping process load with the shipped model) imports without the panel mesh,
the structure and scipy (~0.4 s of imports at every node start).
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .trim import TrimResult, solve_trim, trim

if TYPE_CHECKING:
    from .plant import BOX_USER_UNITS, DEFAULT_ALTITUDE_M, DEFAULT_MESH_LEVEL, DEFAULT_SPEED_MPS, IC3XPlant

__all__ = ["IC3XPlant", "TrimResult", "solve_trim", "trim", "BOX_USER_UNITS", "DEFAULT_ALTITUDE_M",
           "DEFAULT_MESH_LEVEL", "DEFAULT_SPEED_MPS"]

_LAZY = {"IC3XPlant", "BOX_USER_UNITS", "DEFAULT_ALTITUDE_M", "DEFAULT_MESH_LEVEL", "DEFAULT_SPEED_MPS"}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(".plant", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
