"""Kernels compiled ahead of time against numba's JIT: start, bits and step time (issue #15).

    python benchmarks/aot_probe.py [--steps 3000] [--starts 5] [--json out.json]

The stripped-down form of what sim/aot_build.py builds for the stepping process (util/aot.py),
measured on its own: an extension module built with ``numba.pycc`` (pending deprecation in numba;
it needs a C compiler) in a temporary directory, exporting only the fixed step (sim/kernels.py's
``_step``) for the shipped envelope model's rate record, compiled for this host's CPU as the JIT
is (the package's own build is not touched). Then, in one run:

- ``aot_build_s``: the build (numba's compile and the C compiler);
- ``aot_import_s``: a new process importing numpy and then the module (median of ``--starts``),
  and whether numba was loaded by it (``aot_loads_numba``);
- ``jit_start_s``: a new process importing numpy and then the package's compiled step as the
  stepping process does (``warm_kernels``: numba, its cached kernels), median of ``--starts``;
- ``aot_steps_differing``: steps of a ``--steps`` run (2-deg sines on the four fins from trim)
  whose state differs in any bit between the module's step and the JIT's (``sim.kernels.step``),
  and both steps' median time [us] in this process.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

CHILD_AOT = """
import sys, time
t0 = time.perf_counter()
import numpy
sys.path.insert(0, sys.argv[1])
import hsv_aot_probe
print(time.perf_counter() - t0, "numba" in sys.modules)
"""
CHILD_JIT = """
import time
t0 = time.perf_counter()
import numpy
from hsv_rom_sim.realtime.process import warm_kernels
warm_kernels()
print(time.perf_counter() - t0)
"""


def _record():
    from hsv_rom_sim.rom.kernels import record_args
    from hsv_rom_sim.sim.dynamics import load_dynamics
    from hsv_rom_sim.sim.integrators import FixedStepSim, step_params
    from hsv_rom_sim.sim.actuator import FinActuator
    d = load_dynamics({"kind": "rom", "model_path": "envelope"})
    x0, u0 = (np.asarray(a, dtype=float) for a in d.trim)
    sim = FixedStepSim(d, 1e-3, x0, u0, FinActuator())
    p = step_params(sim.actuator, None, 1e-3, x0.size, u0.size)
    return record_args(sim.compiled_record), tuple(p), x0, u0


def build(out: Path, rt: tuple, pt: tuple) -> float:
    from numba import typeof, types
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")            # numba.pycc's pending-deprecation warning
        from numba.pycc import CC
    from hsv_rom_sim.sim import kernels as K
    arr = types.float64[::1]
    sig = types.UniTuple(types.int64, 2)(typeof(rt), typeof(pt), arr, arr, arr, arr, arr, arr,
                                         types.int8[::1])
    cc = CC("hsv_aot_probe")
    cc.output_dir = str(out)
    cc.target_cpu = "host"                         # as the JIT compiles
    cc.export("step", sig)(K._step.py_func)
    t = time.perf_counter()
    cc.compile()
    return time.perf_counter() - t


def fly(step, rt, pt, x0, u0, steps: int, into: bool) -> tuple[np.ndarray, float]:
    n, m, d = x0.size, u0.size, pt[8].shape[0]
    x, f = x0.copy(), u0.copy()
    X, ts = np.empty((steps, n)), np.empty(steps)
    w = np.array([3.0, 5.0, 7.0, 11.0])[:m]
    for k in range(steps):
        cmd = u0 + np.deg2rad(2.0) * np.sin(k * 1e-3 * w)
        a = time.perf_counter_ns()                 # both with their output arrays' allocation
        if into:
            xn, new, fr, st = np.empty(n), np.empty(m), np.empty(m), np.empty(d, dtype=np.int8)
            step(rt, pt, x, f, cmd, xn, new, fr, st)
        else:
            xn, new = step(rt, pt, x, f, cmd)[:2]
        ts[k] = time.perf_counter_ns() - a
        x, f = xn, new
        X[k] = x
    return X, float(np.median(ts) * 1e-3)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--starts", type=int, default=5)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    rt, pt, x0, u0 = _record()
    from hsv_rom_sim.sim import kernels as K
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        res: dict = {"aot_build_s": build(out, rt, pt)}
        aot, jit, loads = [], [], []
        for _ in range(a.starts):                  # alternating, in one run
            t0, numba_loaded = subprocess.run([sys.executable, "-c", CHILD_AOT, str(out)], check=True,
                                              capture_output=True, text=True).stdout.split()
            aot.append(float(t0))
            loads.append(numba_loaded == "True")
            jit.append(float(subprocess.run([sys.executable, "-c", CHILD_JIT], check=True, cwd=REPO,
                                            capture_output=True, text=True).stdout.split()[-1]))
        sys.path.insert(0, tmp)
        import hsv_aot_probe  # type: ignore[import-not-found]
        Xa, ta = fly(hsv_aot_probe.step, rt, pt, x0, u0, a.steps, into=True)
        Xj, tj = fly(K.step, rt, pt, x0, u0, a.steps, into=False)
    res.update(aot_import_s=float(np.median(aot)), aot_import_runs_s=aot, aot_loads_numba=any(loads),
               jit_start_s=float(np.median(jit)), jit_start_runs_s=jit,
               aot_steps=a.steps, aot_steps_differing=int(np.count_nonzero(np.any(Xa != Xj, axis=1))),
               aot_step_us_p50=ta, jit_step_us_p50=tj)
    for k, v in res.items():
        print(f"{k}: {v}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
