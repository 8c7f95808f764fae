"""The fixed step's parameter record, without numba (sim/kernels.py's module docstring says what
each field is): sim/integrators.step_params builds it in a process that may never load numba
(a stepper on kernels built ahead of time, util/aot.py)."""
from __future__ import annotations

from collections import namedtuple

__all__ = ["StepParams"]

#: dt [s], the actuator (L, lag, r), the envelope (lo_all, hi_all, lo, hi, eidx) and the flow
#: guard (fcol, flo, fhi, nflow) of one fixed step (sim/kernels.py)
StepParams = namedtuple("StepParams", ["dt", "L", "lag", "r", "lo_all", "hi_all", "lo", "hi", "eidx",
                                       "fcol", "flo", "fhi", "nflow"])
