"""Building the stepping process's kernels ahead of time (util/aot.py loads them).

    python -m hsv_rom_sim.sim.aot_build [--if-missing]

``numba.pycc`` (pending deprecation in numba 0.68; it needs a C compiler) compiles, for this
host's CPU as numba's JIT does, the Python functions of the fixed step (sim/kernels.py's ``_step``)
and of the single-point rate (rom/kernels.py's ``_rate_point``) for each record type the
stepping process meets (rom/records.py's PolyRate, the paper form; rom/envelope/records.py's
EnvRate, the envelope form), as the entries ``step_r<n>`` and ``rate_r<n>`` (n: the record's field
count, as the compiled code tells record types apart), the envelope form's batch of rates
(``rates_r<n>``, rom/envelope/kernels.py's ``_env_rates_rows``: autopilot_node linearises the
model through it) and the Dryden block (``dryden``, a turbulent run's gusts). ``make setup`` runs
it; 16-35 s, once per installation, package version and CPU.
"""
from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from ..util.aot import MODULE_NAME, aot_path

__all__ = ["build_aot", "main"]


def _examples() -> list[tuple]:
    """A small record of each type, as the plain tuples the entries take: their types are what
    the build needs (each field's dtype and dimensions; the sizes do not matter)."""
    from ..rom.envelope.records import env_rate
    from ..rom.records import poly_rate
    poly = poly_rate(np.array([0, 1]), np.zeros(2), np.ones(2), np.array([[1, 0], [0, 1]]), np.eye(2))
    ex = np.zeros((2, 15), dtype=np.int64)
    ex[1, 0] = 1
    env = env_rate(np.ones(12), np.ones((3, 4)), np.eye(4), np.zeros(15), np.ones(15),
                   [(np.arange(4), ex, np.ones((4, 2))), (np.arange(4, 8), ex, np.ones((4, 2)))])
    return [tuple(poly), tuple(env)]


def build_aot(out: Path | None = None, quiet: bool = False) -> Path:
    """Build the module into ``out`` (default: util/aot.py's :func:`aot_path`); returns its path.
    Written through a temporary directory and a rename: two builds at once are safe."""
    from numba import typeof, types
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")                 # pycc's pending-deprecation warning
        from numba.pycc import CC
    from ..rom import kernels as RK
    from ..rom.envelope import kernels as EK       # EnvRate's rate_into, flow_into, batch
    from . import kernels as SK
    from .actuator import IDEAL_ACTUATOR
    from .integrators import step_params
    target = aot_path() if out is None else Path(out)
    target.parent.mkdir(parents=True, exist_ok=True)
    pt = typeof(tuple(step_params(IDEAL_ACTUATOR, None, 1e-3, 1, 1)))
    arr = types.float64[::1]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        cc = CC(MODULE_NAME)
        cc.output_dir = tmp
        cc.target_cpu = "host"                           # as numba's JIT compiles: the same bits
        cc.verbose = False
        a2, a3 = types.float64[:, ::1], types.float64[:, :, ::1]
        for rt in _examples():
            r, n = typeof(rt), len(rt)
            step_sig = types.UniTuple(types.int64, 2)(r, pt, arr, arr, arr, arr, arr, arr, types.int8[::1])
            cc.export(f"step_r{n}", step_sig)(SK._step.py_func)
            cc.export(f"rate_r{n}", arr(r, arr, arr))(RK._rate_point.py_func)
            if n == len(EK.EnvRate._fields):       # the envelope form's batch (the paper form's is numpy)
                cc.export(f"rates_r{n}", types.void(r, a2, a2, a2, a2, a2))(EK._env_rates_rows.py_func)
        cc.export("dryden", types.void(a2, a2, a2, a2, a3, a3, a2))(SK._dryden.py_func)
        cc.compile()
        built = next(Path(tmp).glob(f"{MODULE_NAME}*"))
        part = target.with_name(f"{target.name}.{os.getpid()}.part")
        shutil.move(str(built), part)
        os.replace(part, target)                         # a reader sees the old file or the new
    if not quiet:
        print(f"hsv_rom_sim: built the stepper's kernels ahead of time in {time.perf_counter() - t0:.1f} s: "
              f"{target}")
    return target


def main(argv: Sequence[str] | None = None) -> int:
    """Build (exit 0), or say why not (exit 1: no numba, no pycc, no C compiler; the stepper
    then starts on numba's JIT)."""
    ap = argparse.ArgumentParser(description="build the stepping process's kernels ahead of time")
    ap.add_argument("--if-missing", action="store_true", help="do nothing when this host's build exists")
    a = ap.parse_args(argv)
    if a.if_missing and aot_path().is_file():
        return 0
    try:
        build_aot()
    except Exception as exc:                             # the JIT serves: say so, do not fail
        print(f"hsv_rom_sim: no ahead-of-time build ({type(exc).__name__}: {exc}); the stepper starts "
              "on numba's JIT (~1.5 s more)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
