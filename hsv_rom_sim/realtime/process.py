"""Starting the stepping process: ``python -m hsv_rom_sim.realtime`` (no ROS in it).

sim_node starts the process *first thing*, before it imports rclpy or reads its parameters: the
child imports numpy and loads the compiled step while the node sets itself up (the two overlap on
a multi-core host): this host's ahead-of-time build (util/aot.py; numba is not loaded) and, on it,
the shipped default model, or without a build numba's kernels from its disk cache. Then it waits
for its configuration, one JSON line on stdin (:class:`~hsv_rom_sim.realtime.loop.StepperConfig`).
EOF before a configuration (the node refused its parameters) ends it quietly. The wake and acknowledgement pipes
(realtime/shm.py ``Wake``) are inherited by the child; their descriptors travel as arguments.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any, Callable, Protocol, Sequence

from . import shm as S
from .loop import StepperConfig, run_stepper
from .spawn import StepperProcess, Wake, spawn_stepper

__all__ = ["StepperProcess", "spawn_stepper", "start_stepper", "wait_ready", "load_kernels", "compiled_spec",
           "warm_kernels", "main"]


def start_stepper(cfg: StepperConfig, python: str | None = None, stderr: Any = None) -> StepperProcess:
    """Spawn and configure at once (tests, benchmarks)."""
    sp = spawn_stepper(python, stderr)
    sp.configure(cfg)
    return sp


class _Polled(Protocol):
    def poll(self) -> int | None: ...


def wait_ready(shared: S.SharedSim, proc: _Polled,
               timeout_s: float = 60.0, cancel: Callable[[], bool] | None = None) -> None:
    """Wait until the stepper wrote its first record; raise with its exit status if it died, and
    RuntimeError at once when ``cancel()`` turns true (the node was asked to stop meanwhile)."""
    end = time.monotonic() + timeout_s
    while shared.status == S.Status.STARTING or int(shared.ctl[S.HEAD]) < 0:
        if shared.status == S.Status.ERROR or proc.poll() is not None:
            raise RuntimeError(f"stepper failed to start (exit code {proc.poll()}); see its message above")
        if cancel is not None and cancel():
            raise RuntimeError("stopped while the stepper was starting")
        if time.monotonic() > end:
            raise TimeoutError(f"stepper not ready after {timeout_s} s")
        time.sleep(0.002)


def load_kernels() -> bool:
    """Load this host's ahead-of-time build of the kernels (util/aot.py: no numba), else say so
    on stderr and load numba's (warm_kernels); returns whether the build serves."""
    from ..util.aot import aot_path, load_aot
    if load_aot() is not None:
        return True
    from ..util.jit import jit_available
    if jit_available():
        print(f"stepper: no ahead-of-time build of the kernels for this host ({aot_path().parent.name}): "
              "numba's JIT starts them (~1.5 s more); `python -m hsv_rom_sim.sim.aot_build` builds "
              "them once", file=sys.stderr, flush=True)
    warm_kernels()
    return False


def compiled_spec(spec: dict[str, Any], aot: bool) -> dict[str, Any]:
    """The dynamics spec the stepper loads: the ahead-of-time build's rate where it serves and
    the spec leaves ``compiled`` open."""
    return {**spec, "compiled": "aot"} if aot and spec.get("compiled") is None else spec


def warm_kernels() -> None:
    """Load (or, the first time after installation, compile) the compiled rate and step by
    running them once on a tiny model; they serve every model of the form afterwards."""
    from ..util.jit import jit_available
    if not jit_available():
        return
    import numpy as np
    from ..rom.kernels import poly_rate, rate_point
    from ..sim import kernels as K
    from ..sim.actuator import IDEAL_ACTUATOR
    from ..sim.integrators import step_params
    rec = poly_rate(np.array([0, 1]), np.zeros(2), np.ones(2), np.array([[1, 0], [0, 1]]), np.eye(2))
    x, u = np.zeros(1), np.zeros(1)
    rate_point(rec, x, u)
    K.step(rec, step_params(IDEAL_ACTUATOR, None, 1e-3, 1, 1), x, u, u)


#: the dynamics spec sim_node sends for its default model (sim.config.dynamics_spec), on the build
DEFAULT_DYNAMICS: dict[str, Any] = {"kind": "rom", "model_path": None, "plant_modules": [], "compiled": "aot"}


def _default_dynamics() -> tuple[dict[str, Any], Any] | None:
    """(spec, dynamics) of the shipped default model on the ahead-of-time build, or None."""
    from ..sim.dynamics import load_dynamics
    try:
        return DEFAULT_DYNAMICS, load_dynamics(DEFAULT_DYNAMICS)
    except Exception:             # no default model here, or it does not load: the node's spec decides
        return None


def _same_dynamics(spec: dict[str, Any], early: dict[str, Any]) -> bool:
    """Whether ``spec`` loads what ``early`` loaded: the same keys and values, the model path
    resolved (None, "default" and the default model's file are one model)."""
    from ..rom.model_file import shipped_model_path
    if set(spec) != set(early) or any(spec[k] != early[k] for k in spec if k != "model_path"):
        return False
    return shipped_model_path(spec["model_path"]).resolve() == shipped_model_path(early["model_path"]).resolve()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="hsv_rom_sim stepping process (started by sim_node)")
    ap.add_argument("--stdin", action="store_true", help="read the JSON config from stdin")
    ap.add_argument("--config", help="JSON config file")
    ap.add_argument("--wake-fd", type=int, help="read end of the wake pipe")
    ap.add_argument("--ack-fd", type=int, help="write end of the acknowledgement pipe")
    ap.add_argument("--no-warm", action="store_true", help="do not load the compiled step early")
    a = ap.parse_args(argv)
    aot = False if a.no_warm else load_kernels()
    # the shipped default model, built while the node sets itself up (its configuration comes
    # ~0.6 s later on a 2-core host): taken when the configuration names that model, else unused
    early = _default_dynamics() if aot else None
    if a.stdin:
        raw = sys.stdin.readline()
    elif a.config:
        with open(a.config) as fh:
            raw = fh.read()
    else:
        ap.error("need --stdin or --config")
    if not raw.strip():
        return 0                              # dismissed before a configuration: nothing to do
    cfg = StepperConfig(**json.loads(raw))
    wake = Wake(a.wake_fd, None) if a.wake_fd is not None else None
    ack = Wake(None, a.ack_fd) if a.ack_fd is not None else None
    cfg.dynamics = compiled_spec(cfg.dynamics, aot)
    dyn = early[1] if early is not None and _same_dynamics(cfg.dynamics, early[0]) else None
    return run_stepper(cfg, wake, ack, dyn)
