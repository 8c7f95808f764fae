"""Training-envelope check: is the simulated state (and fin position) inside the model's box?

A ROM trained on a box extrapolates outside it and often diverges (Klock & Cesnik 2017, section
IV, Figure 5). The envelope compares every box variable that is a state or an input of the model
with the box bounds (widened by ``rtol`` of each width) and reports, per variable, -1 (below),
0 (inside) or +1 (above). Policies, applied by the fixed-step simulator:

- ``warn``: keep stepping and report the variables outside;
- ``hold``: discard the step that would leave the box and pause at the last state inside it;
- ``stop``: keep the step that left the box and end the run.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from ..plants.base import SampleBox

__all__ = ["Envelope", "FlowEnvelope", "POLICIES", "describe_status", "make_envelope"]

POLICIES = ("warn", "hold", "stop")


@dataclass(frozen=True)
class _Index:
    state_cols: np.ndarray   # positions in the state vector of the checked state variables
    state_rows: np.ndarray   # positions of those in ``names``
    input_cols: np.ndarray
    input_rows: np.ndarray


class Envelope:
    """Box check over named states and inputs.

    ``compiled_check``: the compiled step (sim/kernels.py) checks it through ``lo_all``/``hi_all``
    (False for :class:`FlowEnvelope`, whose flow variables the compiled step checks only for a
    rate record that computes them, sim.integrators.FixedStepSim; else Python after the step).

    ``names`` (d,) are the checked variables (box order, minus ``ignore`` and any box variable
    the model does not have); ``lo``, ``hi`` (d,) their widened bounds in SI units.
    """

    def __init__(self, box: SampleBox, state_names: Sequence[str], input_names: Sequence[str],
                 policy: str = "warn", ignore: Iterable[str] = (), rtol: float = 0.0) -> None:
        if policy not in POLICIES:
            raise ValueError(f"envelope_policy: must be one of {list(POLICIES)}, got {policy!r}")
        rtol = float(rtol)
        if not (np.isfinite(rtol) and rtol >= 0):
            raise ValueError(f"envelope_tolerance: must be a number >= 0 (fraction of each box width), "
                             f"got {rtol!r}")
        ignore = tuple(ignore)
        known = set(box.names) | set(state_names) | set(input_names)
        unknown = [n for n in ignore if n not in known]
        if unknown:
            raise ValueError(f"envelope_ignore: {unknown} are not variables of the model "
                             f"(states {list(state_names)}, inputs {list(input_names)})")
        self.policy = policy
        self.rtol = rtol
        self.compiled_check = True
        s_idx = {n: i for i, n in enumerate(state_names)}
        u_idx = {n: i for i, n in enumerate(input_names)}
        names = [n for n in box.names if n not in ignore and (n in s_idx or n in u_idx)]
        #: states and inputs outside the box's variables (not checked: the model does not take them)
        self.unchecked = tuple(n for n in (*state_names, *input_names) if n not in box.names)
        self.names: tuple[str, ...] = tuple(names)
        self._box_dim = len(names)               # the variables gathered from [x; u]
        sub = box.subset(names) if names else None
        width = (sub.hi - sub.lo) if sub is not None else np.zeros(0)
        self.lo = (sub.lo - rtol * width) if sub is not None else np.zeros(0)
        self.hi = (sub.hi + rtol * width) if sub is not None else np.zeros(0)
        self.units = sub.units if sub is not None else ()
        rows_s = [i for i, n in enumerate(names) if n in s_idx]
        rows_u = [i for i, n in enumerate(names) if n not in s_idx]
        self._ix = _Index(np.array([s_idx[names[i]] for i in rows_s], dtype=np.intp),
                          np.array(rows_s, dtype=np.intp),
                          np.array([u_idx[names[i]] for i in rows_u], dtype=np.intp),
                          np.array(rows_u, dtype=np.intp))
        #: bounds (n + m,) over the whole [states, inputs] vector (+-inf where unchecked)
        n_s, n_u = len(state_names), len(input_names)
        self.lo_all = np.full(n_s + n_u, -np.inf)
        self.hi_all = np.full(n_s + n_u, np.inf)
        self.lo_all[self._ix.state_cols] = self.lo[self._ix.state_rows]
        self.hi_all[self._ix.state_cols] = self.hi[self._ix.state_rows]
        self.lo_all[n_s + self._ix.input_cols] = self.lo[self._ix.input_rows]
        self.hi_all[n_s + self._ix.input_cols] = self.hi[self._ix.input_rows]
        self._n_s = n_s
        #: (d,) index of each checked variable in the [states, inputs] vector
        self.point_index = np.empty(len(names), dtype=np.intp)
        self.point_index[self._ix.state_rows] = self._ix.state_cols
        self.point_index[self._ix.input_rows] = n_s + self._ix.input_cols

    @property
    def dim(self) -> int:
        return len(self.names)

    def values(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Checked variables (..., d) gathered from states (..., n) and inputs (..., m)."""
        x = np.asarray(x)
        u = np.asarray(u)
        out = np.empty(np.broadcast_shapes(x.shape[:-1], u.shape[:-1]) + (self._box_dim,))
        out[..., self._ix.state_rows] = x[..., self._ix.state_cols]
        out[..., self._ix.input_rows] = u[..., self._ix.input_cols]
        return out

    def status(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """int8 (..., d): -1 below lo, 0 inside, +1 above hi (NaN counts as above)."""
        v = self.values(x, u)
        return (~(v <= self.hi)).astype(np.int8) - (v < self.lo).astype(np.int8)

    def inside_point(self, x: np.ndarray, u: np.ndarray) -> bool:
        """Fast single-point test: x (n,), u (m,) inside (NaN in a checked variable is outside)."""
        w = np.concatenate((x, u))
        return bool((w >= self.lo_all).all() and (w <= self.hi_all).all())

    def inside(self, x: np.ndarray, u: np.ndarray) -> np.ndarray | bool:
        """True where every checked variable is inside (NaN is outside); shape (...)."""
        v = self.values(x, u)
        res = np.all((v >= self.lo) & (v <= self.hi), axis=-1)
        return bool(res) if res.ndim == 0 else res


class FlowEnvelope(Envelope):
    """The envelope guard in flow variables (an envelope-form ROM, rom/envelope/): the flow
    variables W = ``flow(X, U)`` (airspeed, alpha, beta, rates, altitude, bending...) inside
    ``flow_box`` and the listed states and inputs (theta, fins) inside ``state_box``, so that a
    departure is flagged where the model's inputs leave the training envelope, before it
    extrapolates. ``names`` are the flow variables then the states/inputs (same status, policies
    and tolerance as :class:`Envelope`). Checked by the compiled step when the model's rate record
    computes the flow variables (sim/kernels.py, :meth:`flow_checks`), else in Python after it."""

    def __init__(self, flow: Callable[[np.ndarray, np.ndarray], np.ndarray], flow_names: Sequence[str],
                 flow_box: SampleBox, state_box: SampleBox, state_names: Sequence[str],
                 input_names: Sequence[str], policy: str = "warn", ignore: Iterable[str] = (),
                 rtol: float = 0.0,
                 flow_point: Callable[[np.ndarray, np.ndarray], Sequence[float]] | None = None) -> None:
        ignore = tuple(ignore)
        unknown = [n for n in ignore if n not in set(state_box.names) | set(flow_box.names)
                   | set(state_names) | set(input_names)]
        if unknown:
            raise ValueError(f"envelope_ignore: {unknown} are not variables of the model "
                             f"(flow {list(flow_box.names)}, states {list(state_names)})")
        super().__init__(state_box, state_names, input_names, policy,
                         [n for n in ignore if n in state_box.names], rtol)
        self.compiled_check = False
        self._flow = flow
        fnames = [n for n in flow_box.names if n not in ignore]
        self._fcols = np.array([list(flow_names).index(n) for n in fnames], dtype=np.intp)
        fb = flow_box.subset(fnames) if fnames else None
        width = (fb.hi - fb.lo) if fb is not None else np.zeros(0)
        flo = (fb.lo - self.rtol * width) if fb is not None else np.zeros(0)
        fhi = (fb.hi + self.rtol * width) if fb is not None else np.zeros(0)
        self._nf = len(fnames)
        self._base_dim = len(self.names)
        self.names = tuple(fnames) + self.names
        self.lo = np.concatenate([flo, self.lo])
        self.hi = np.concatenate([fhi, self.hi])
        self.units = (fb.units if fb is not None else ()) + tuple(self.units)
        # states and inputs that reach no checked variable (probed: a change of each one moves
        # no checked flow variable), e.g. x, y and the free angles of a flat-Earth vehicle
        sn, un = tuple(state_names), tuple(input_names)
        rng = np.random.default_rng(0)
        x_p, u_p = 0.5 + rng.random(len(sn)), 0.5 + rng.random(len(un))
        with np.errstate(all="ignore"):
            w_p = flow(x_p[None], u_p[None])[0, self._fcols]
            free = []
            for i, name in enumerate(sn + un):
                xq, uq = x_p.copy(), u_p.copy()
                if i < len(sn):
                    xq[i] += 0.1
                else:
                    uq[i - len(sn)] += 0.1
                moved = not np.array_equal(flow(xq[None], uq[None])[0, self._fcols], w_p)
                if not moved and name not in self.names:
                    free.append(name)
        self.unchecked = tuple(free)
        self._flow_point = flow_point
        self._fchecks = [(int(c), float(a), float(b)) for c, a, b in zip(self._fcols, flo, fhi)]
        self._fnames, self._flo, self._fhi = tuple(fnames), flo, fhi
        #: the flow variables are not in [x; u]: -1 marks them in point_index
        self.point_index = np.concatenate([np.full(self._nf, -1, dtype=np.intp), self.point_index])

    def checks_flow_of(self, names: Sequence[str]) -> bool:
        """Whether every flow variable this guard checks is among ``names``."""
        return set(self._fnames) <= set(names)

    def flow_checks(self, names: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(cols (f,) int64 of the checked flow variables in ``names``, lo (f,), hi (f,)): the
        flow part of :meth:`inside_point` for a compiled step whose flow vector is ``names``."""
        cols = np.array([list(names).index(n) for n in self._fnames], dtype=np.int64)
        return cols, np.array(self._flo, dtype=float), np.array(self._fhi, dtype=float)

    def values(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        lead = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
        X = np.broadcast_to(x, lead + x.shape[-1:]).reshape(-1, x.shape[-1])
        U = np.broadcast_to(u, lead + u.shape[-1:]).reshape(-1, u.shape[-1])
        with np.errstate(all="ignore"):
            W = self._flow(X, U)[:, self._fcols]
        out = np.empty(lead + (self.dim,))
        out[..., :self._nf] = W.reshape(lead + (self._nf,))
        out[..., self._nf:] = super().values(x, u)
        return out

    def inside_point(self, x: np.ndarray, u: np.ndarray) -> bool:
        """One point, the per-step path: scalar flow variables (``flow_point``) when given."""
        if self._flow_point is None:
            v = self.values(x[None, :], u[None, :])[0]
            return bool((v >= self.lo).all() and (v <= self.hi).all())
        w = self._flow_point(x, u)
        for c, lo, hi in self._fchecks:
            val = w[c]
            if not (lo <= val <= hi):             # NaN is outside
                return False
        return Envelope.inside_point(self, x, u)


def make_envelope(dyn: Any, state_names: Sequence[str] | None = None,
                  input_names: Sequence[str] | None = None, policy: str = "warn",
                  ignore: Iterable[str] = (), rtol: float = 0.0, box: SampleBox | None = None) -> Envelope:
    """The envelope a simulator checks for dynamics ``dyn``: its flow guard (a
    :class:`FlowEnvelope`) when it has one (``dyn.flow_guard``: an envelope-form ROM), else the
    box check over ``box`` (default ``dyn.envelope_box``)."""
    sn = tuple(dyn.state_names if state_names is None else state_names)
    inn = tuple(dyn.input_names if input_names is None else input_names)
    guard = getattr(dyn, "flow_guard", None)
    if guard is not None and box is None:
        flow_fn, flow_names, flow_box, state_box = guard[:4]
        point = guard[4] if len(guard) > 4 else None
        return FlowEnvelope(flow_fn, flow_names, flow_box, state_box, sn, inn, policy, ignore, rtol,
                            flow_point=point)
    return Envelope(dyn.envelope_box if box is None else box, sn, inn, policy, ignore, rtol)


def describe_status(env: Envelope, status: np.ndarray, values: np.ndarray | None = None) -> dict[str, str]:
    """Per-variable text for diagnostics: 'ok' or 'above max 0.5 rad (0.61)'."""
    out: dict[str, str] = {}
    for i, name in enumerate(env.names):
        s = int(status[i])
        unit = env.units[i] if i < len(env.units) else ""
        if s == 0:
            out[name] = "ok"
        else:
            bound = env.hi[i] if s > 0 else env.lo[i]
            word = "above max" if s > 0 else "below min"
            val = f" (value {values[i]:.6g})" if values is not None else ""
            out[name] = f"{word} {bound:.6g} {unit}{val}".replace("  ", " ")
    return out
