"""The manoeuvre suite of issue 18 (item 4): definitions and the batched runner (no ROS).

Every manoeuvre flies from trim with the package's fixed step (ideal actuator, then classical
RK4 with the fins held, dt = 1 ms; :func:`sim.integrators.step_batch`). Open-loop manoeuvres
are fin schedules about trim built from :mod:`sim.maneuvers` shapes, in per-fin degrees along
the three mixes of the X-fin layout::

    pitch  E = (+1, +1, +1, +1)      (the paper's top-hat moves every fin +1 deg)
    yaw    Y = (-1, +1, -1, +1)
    roll   A = (+1, +1, -1, -1)

so "pitch doublet 5 deg" moves every fin +-5 deg about trim. Closed-loop manoeuvres fly the
autopilot of :mod:`control.autopilot` exactly as :func:`control.closed_loop.fly_closed_loop`
(and autopilot_node in lockstep) does: every ``control_every`` steps it reads the state through
the odometry conversions and the attitude references, and its command holds until the next.

:func:`fly_batch` flies several manoeuvres as rows of one batch (each row independent; the
batched rate function sees the rows still flying, so a plant's per-call overhead is shared). It
also measures each row's share of the integration's wall time: every step's wall time (the
batched actuator + RK4 call, not the autopilot's) divided equally among the rows in that step
(``wall_share_s``) - how the benchmark reports the reference plant's time; the autopilot's own
time (the odometry conversions and the law) is kept apart (``info['autopilot_s']``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..util.units import DEG
from .integrators import _rate_of, step_batch
from .maneuvers import Doublet, Schedule, SineSweep, TopHat

__all__ = ["MIX_PITCH", "MIX_YAW", "MIX_ROLL", "Manoeuvre", "SuiteRun", "suite", "quick_suite",
           "fly_batch", "single_run_wall_s", "DT_S", "CONTROL_EVERY"]

DT_S = 1e-3
CONTROL_EVERY = 5                       # the autopilot at 200 Hz on 1-kHz steps
MIX_PITCH = np.array([1.0, 1.0, 1.0, 1.0])
MIX_YAW = np.array([-1.0, 1.0, -1.0, 1.0])
MIX_ROLL = np.array([1.0, 1.0, -1.0, -1.0])
_MIX = {"pitch": MIX_PITCH, "yaw": MIX_YAW, "roll": MIX_ROLL}


@dataclass(frozen=True)
class Manoeuvre:
    """One manoeuvre: ``parts`` (open loop: schedules of fin deviations about trim [rad], summed)
    or ``steps`` (closed loop: ``control.closed_loop.parse_steps`` strings), ``t_end_s`` long."""

    name: str
    t_end_s: float
    text: str
    parts: tuple[Schedule, ...] = ()
    steps: tuple[str, ...] = ()

    @property
    def closed(self) -> bool:
        return bool(self.steps)

    def n_steps(self, dt_s: float = DT_S) -> int:
        return int(round(self.t_end_s / dt_s))

    def commands(self, u0: np.ndarray, dt_s: float = DT_S) -> np.ndarray:
        """Open loop: the fin commands (K, m) at t_k = k dt [rad]."""
        t = np.arange(self.n_steps(dt_s)) * dt_s
        out = np.broadcast_to(np.asarray(u0, float), (t.size, np.size(u0))).copy()
        for s in self.parts:
            out += s(t)
        return out


def _part(kind: str, axis: str, amp_deg: float, t_end: float, **kw: Any) -> Schedule:
    cls = {"doublet": Doublet, "tophat": TopHat, "sweep": SineSweep}[kind]
    return cls(base=np.zeros(4), amplitude=amp_deg * DEG * _MIX[axis], duration_s=t_end, **kw)


def _ol(name: str, t_end: float, text: str, *parts: tuple[Any, ...]) -> Manoeuvre:
    return Manoeuvre(name, t_end, text,
                     parts=tuple(_part(k, ax, a, t_end, **kw) for k, ax, a, kw in parts))


def _cl(name: str, t_end: float, text: str, *steps: str) -> Manoeuvre:
    return Manoeuvre(name, t_end, text, steps=tuple(steps))


def suite() -> list[Manoeuvre]:
    """The 21 manoeuvres (docs/envelope-model.md, "The manoeuvre suite"). Doublet widths are such
    that the reference plant stays inside the envelope; ``yaw_doublet_1deg_w05`` (the issue's
    case) drives beta past 3 deg and is scored only while inside."""
    def D(s: float, w: float) -> dict[str, float]:
        return {"start_s": s, "width_s": w}

    def S(s: float, T: float, f0: float, f1: float) -> dict[str, float]:
        return {"start_s": s, "sweep_s": T, "f0_hz": f0, "f1_hz": f1}
    return [
        _ol("paper_tophat_1deg", 3.0, "paper case: every fin +1 deg for 1 s from 0.5 s, 3 s",
            ("tophat", "pitch", 1.0, D(0.5, 1.0))),
        _ol("pitch_doublet_1deg", 10.0, "pitch doublet +-1 deg, 0.5-s halves, 10 s",
            ("doublet", "pitch", 1.0, D(0.5, 0.5))),
        _ol("pitch_doublet_3deg", 10.0, "pitch doublet +-3 deg, 0.25-s halves, 10 s",
            ("doublet", "pitch", 3.0, D(0.5, 0.25))),
        _ol("pitch_doublet_5deg", 10.0, "pitch doublet +-5 deg, 0.15-s halves, 10 s",
            ("doublet", "pitch", 5.0, D(0.5, 0.15))),
        _ol("yaw_doublet_1deg", 10.0, "yaw doublet +-1 deg, 0.2-s halves, 10 s",
            ("doublet", "yaw", 1.0, D(0.5, 0.2))),
        _ol("yaw_doublet_3deg", 10.0, "yaw doublet +-3 deg, 0.1-s halves, 10 s",
            ("doublet", "yaw", 3.0, D(0.5, 0.1))),
        _ol("yaw_doublet_5deg", 10.0, "yaw doublet +-5 deg, 0.05-s halves, 10 s",
            ("doublet", "yaw", 5.0, D(0.5, 0.05))),
        _ol("yaw_doublet_1deg_w05", 10.0, "yaw doublet +-1 deg, 0.5-s halves (the issue's case), 10 s",
            ("doublet", "yaw", 1.0, D(0.5, 0.5))),
        _ol("roll_doublet_1deg", 10.0, "roll doublet +-1 deg, 0.4-s halves, 10 s",
            ("doublet", "roll", 1.0, D(0.5, 0.4))),
        _ol("roll_doublet_5deg", 10.0, "roll doublet +-5 deg, 0.08-s halves, 10 s",
            ("doublet", "roll", 5.0, D(0.5, 0.08))),
        _ol("roll_pulse_0.5deg", 10.0, "roll pulse 0.5 deg for 0.5 s (keeps rolling), 10 s",
            ("tophat", "roll", 0.5, D(0.5, 0.5))),
        _ol("combined_doublet", 10.0, "pitch 1 + yaw 0.5 + roll 0.5 deg doublets, staggered, 10 s",
            ("doublet", "pitch", 1.0, D(0.5, 0.4)), ("doublet", "yaw", 0.5, D(0.7, 0.25)),
            ("doublet", "roll", 0.5, D(0.9, 0.3))),
        _ol("pitch_sweep_30s", 30.0, "pitch sine sweep 1 deg, 0.1-10 Hz linear over 29 s, 30 s",
            ("sweep", "pitch", 1.0, S(0.5, 29.0, 0.1, 10.0))),
        _ol("yaw_sweep_20s", 20.0, "yaw sine sweep 0.5 deg, 0.1-10 Hz over 19 s, 20 s",
            ("sweep", "yaw", 0.5, S(0.5, 19.0, 0.1, 10.0))),
        _ol("roll_sweep_20s", 20.0, "roll sine sweep 0.3 deg, 0.5-10 Hz over 19 s, 20 s",
            ("sweep", "roll", 0.3, S(0.5, 19.0, 0.5, 10.0))),
        _ol("pitch_doublet_1deg_30s", 30.0, "pitch doublet +-1 deg, 0.5-s halves, 30 s",
            ("doublet", "pitch", 1.0, D(0.5, 0.5))),
        _ol("yaw_doublet_1deg_30s", 30.0, "yaw doublet +-1 deg, 0.2-s halves, 30 s",
            ("doublet", "yaw", 1.0, D(0.5, 0.2))),
        _cl("cl_pitch_step", 30.0, "autopilot: theta +1.5 deg at 1 s, 30 s", "theta,1.0,none,1.5"),
        _cl("cl_roll_step", 30.0, "autopilot: phi 20 deg from 1 s to 15 s, 30 s", "phi,1.0,15.0,20.0"),
        _cl("cl_yaw_step", 30.0, "autopilot: psi +2 deg at 1 s, 30 s", "psi,1.0,none,2.0"),
        _cl("cl_combined", 30.0, "autopilot: theta +1 (1-22 s), phi 15 (5-18 s), psi +1.5 deg "
            "(from 10 s), 30 s", "theta,1.0,22.0,1.0", "phi,5.0,18.0,15.0", "psi,10.0,none,1.5"),
    ]


def quick_suite(t_end_s: float = 0.3) -> list[Manoeuvre]:
    """A few short manoeuvres (CI smoke): one per axis, a combined one, a closed-loop one."""
    def D(s: float, w: float) -> dict[str, float]:
        return {"start_s": s, "width_s": w}
    t = float(t_end_s)
    return [
        _ol("q_pitch_doublet_1deg", t, "pitch doublet +-1 deg, 0.05-s halves",
            ("doublet", "pitch", 1.0, D(0.02, 0.05))),
        _ol("q_yaw_doublet_1deg", t, "yaw doublet +-1 deg, 0.05-s halves",
            ("doublet", "yaw", 1.0, D(0.02, 0.05))),
        _ol("q_roll_doublet_1deg", t, "roll doublet +-1 deg, 0.05-s halves",
            ("doublet", "roll", 1.0, D(0.02, 0.05))),
        _ol("q_combined_doublet", t, "pitch 1 + yaw 0.5 + roll 0.5 deg doublets",
            ("doublet", "pitch", 1.0, D(0.02, 0.05)), ("doublet", "yaw", 0.5, D(0.04, 0.05)),
            ("doublet", "roll", 0.5, D(0.06, 0.05))),
        _cl("q_cl_steps", t, "autopilot: theta +0.5, phi 2, psi 0.5 deg at 0.02 s",
            "theta,0.02,none,0.5", "phi,0.02,none,2.0", "psi,0.02,none,0.5"),
    ]


@dataclass
class SuiteRun:
    """One row of a batch: states x (K+1, n), fins (K+1, m), commands (K, m), its share of the
    batch's wall time [s], and the step at which it diverged (None: it did not)."""

    name: str
    t: np.ndarray
    x: np.ndarray
    fins: np.ndarray
    commands: np.ndarray
    wall_share_s: float
    diverged_step: int | None = None
    info: dict[str, Any] = field(default_factory=dict)


def fly_batch(dyn: Any, mans: Sequence[Manoeuvre], gains: Any = None, dt_s: float = DT_S,
              control_every: int = CONTROL_EVERY, x0: np.ndarray | None = None,
              progress: Any = None) -> list[SuiteRun]:
    """Fly ``mans`` on ``dyn`` (a ROM, the reference plant, any dynamics with ``rates`` and
    ``trim``) as rows of one batch; ``gains`` (an ``AutopilotGains``) for the closed-loop rows.
    A row that goes non-finite stops there (its trajectory is NaN after)."""
    from ..control.closed_loop import AutopilotLoop, parse_steps
    rates = _rate_of(dyn, batched=True)
    xt, ut = (np.asarray(a, dtype=float) for a in dyn.trim)
    xs = xt if x0 is None else np.asarray(x0, dtype=float)
    n_rows, n, m = len(mans), xs.size, ut.size
    Ks = np.array([mm.n_steps(dt_s) for mm in mans])
    K = int(Ks.max()) if n_rows else 0
    closed = np.array([mm.closed for mm in mans], dtype=bool)
    if closed.any() and gains is None:
        raise ValueError("fly_batch: closed-loop manoeuvres need the autopilot's gains")
    cmds = [mm.commands(ut, dt_s) if not mm.closed else None for mm in mans]
    t_all = np.arange(K + 1) * dt_s
    ci = np.flatnonzero(closed)
    steps = [parse_steps(list(mans[int(i)].steps)) for i in ci]
    loop = AutopilotLoop(dyn.state_names, gains, steps, dt_s, ci.size, control_every, u_start=ut,
                         per_run_steps=True) if ci.size else None
    X = np.full((n_rows, K + 1, n), np.nan)
    F = np.full((n_rows, K + 1, m), np.nan)
    C = np.full((n_rows, K, m), np.nan)
    X[:, 0], F[:, 0] = xs, ut
    x = np.repeat(xs[None], n_rows, 0)
    f = np.repeat(ut[None], n_rows, 0)
    u = np.repeat(ut[None], n_rows, 0)
    alive = np.ones(n_rows, dtype=bool)
    diverged: list[int | None] = [None] * n_rows
    share = np.zeros(n_rows)
    ap_s = np.zeros(n_rows)
    for k in range(K):
        act = alive & (k < Ks)
        if not act.any():
            break
        if loop is not None and k % control_every == 0:
            t0 = time.perf_counter()
            u[ci] = loop.command(k, x[ci])
            ap_s[ci] += (time.perf_counter() - t0) / ci.size
        for i in np.flatnonzero(act & ~closed):
            u[i] = cmds[i][k]                                   # type: ignore[index]
        ia = np.flatnonzero(act)
        t0 = time.perf_counter()
        x1, f1, ok = step_batch(rates, x[ia], f[ia], u[ia], dt_s)
        share[ia] += (time.perf_counter() - t0) / ia.size
        C[ia, k] = u[ia]
        good, bad = ia[ok], ia[~ok]
        x[good], f[good] = x1[ok], f1[ok]
        X[good, k + 1], F[good, k + 1] = x1[ok], f1[ok]
        for i in bad:
            alive[i] = False
            diverged[i] = k
        if progress is not None and (k + 1) % 1000 == 0:
            progress(k + 1, K)
    return [SuiteRun(mm.name, t_all[: Ks[i] + 1], X[i, : Ks[i] + 1], F[i, : Ks[i] + 1],
                     C[i, : Ks[i]], float(share[i]), diverged[i],
                     {"dt": dt_s, "autopilot_s": float(ap_s[i])})
            for i, mm in enumerate(mans)]


def single_run_wall_s(dyn: Any, man: Manoeuvre, gains: Any = None, dt_s: float = DT_S,
                      control_every: int = CONTROL_EVERY) -> tuple[float, np.ndarray, float]:
    """One manoeuvre flown alone as a user flies it: returns the wall time [s] of its integration
    (open loop: :func:`sim.integrators.simulate_rk4`, the whole loop one compiled call for a
    compiled model; closed loop: the steps of :func:`control.closed_loop.fly_closed_loop`, the
    same loop, its fixed steps timed), its states (K+1, n), and the whole run's wall time
    (closed loop: with the autopilot and the odometry conversions)."""
    from ..control.closed_loop import AutopilotLoop, fly_steps, parse_steps
    from .integrators import FixedStepSim, simulate_rk4
    xt, ut = (np.asarray(a, dtype=float) for a in dyn.trim)
    if not man.closed:
        cmds = man.commands(ut, dt_s)
        t0 = time.perf_counter()
        tr = simulate_rk4(dyn, xt, cmds, dt_s, n_steps=cmds.shape[0])
        w = time.perf_counter() - t0
        return w, tr.x, w
    steps = parse_steps(list(man.steps))
    K = man.n_steps(dt_s)
    X = np.full((K + 1, xt.size), np.nan)
    t_all = time.perf_counter()
    sim = FixedStepSim(dyn, dt_s, xt, ut)
    loop = AutopilotLoop(dyn.state_names, gains, steps, dt_s, 1, control_every, u_start=ut)
    _, _, step_s = fly_steps(loop, sim, K, X, np.empty((K + 1, ut.size)), np.empty((K, ut.size)))
    return step_s, X, time.perf_counter() - t_all
