"""The flight envelope the suite is scored in, and the suite's metrics (issue 18 item 4; no ROS).

**Envelope** (:class:`FlightEnvelope`), about the trim, in flow variables: airspeed V trim +-100
m/s, alpha trim +-5 deg, beta +-3 deg, p +-90 deg/s, q and r +-40 deg/s, altitude trim +-2 km,
|theta| <= 60 deg, every fin trim +-5 deg (a 1e-9-rad tolerance on the fins: trims solved in
different processes differ by ~1e-12). Roll and yaw angles are unrestricted; the bending states
are not bounded ("as far as the plant goes").

**State widths** for range normalisation (the envelope's extent in each state):
u, v, w from the envelope's corners (u: V_hi cos(alpha_lo) - V_lo cos(alpha_hi) cos(beta_max);
v: 2 V_hi sin(beta_max); w: V_hi sin(alpha_hi) - V_lo sin(alpha_lo) cos(beta_max)); p 180, q and
r 80 deg/s; x, y, z 4,000 m (the altitude width); phi and psi 360 deg, theta 120 deg; the bending
states the range of the static deflection over the rigid envelope, widened by 50 % each side, and
omega times that static span for the rates (measured on the plant by the issue-18 prototype:
eta1 6.3e-4, eta2 1.13e-3, eta1dot 0.120, eta2dot 0.213).

**Metrics** of one manoeuvre (:func:`score`), counted from t = 0 up to the reference's first exit
from the envelope: eq. 16 (:func:`metrics.normalized_error`, |x_ref - x_rom| / max_t |x_ref|)
mean over time and the *moving* states and max over both; a state is moving when its reference
moves by more than ``k`` times its envelope width (max_t |x_ref(t) - x_ref(0)| > k width). Two
definitions are reported: k = 1e-3 (the headline: a state that moves less than 0.1 % of its
envelope width is, for a user, still; its eq. 16 divides by its own tiny peak and measures
rounding-level drift) and k = 1e-6 (strict). Range-normalised error: max_t |x_ref - x_rom| / width
over all states. ``left_envelope_s``: the time the reference spends outside the envelope.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..metrics import normalized_error
from ..util.units import DEG

__all__ = ["FlightEnvelope", "flow_variables", "score", "moving", "model_envelope", "MOVING_HEADLINE",
           "MOVING_STRICT", "ETA_WIDTHS", "FLOW_NAMES", "envelope_samples"]

MOVING_HEADLINE = 1e-3
MOVING_STRICT = 1e-6
#: bending widths measured by the prototype (module docstring): eta1, eta2, eta1dot, eta2dot
ETA_WIDTHS = (6.3e-4, 1.13e-3, 0.120, 0.213)
FLOW_NAMES = ("V", "alpha", "beta", "p", "q", "r", "dh")
_FIN_TOL = 1e-9


def flow_variables(X: np.ndarray, state_names: Sequence[str], z_trim: float = 0.0) -> np.ndarray:
    """(..., 7): V [m/s], alpha, beta [rad], p q r [rad/s], altitude change dh [m] = -(z - z_trim)."""
    i = {s: state_names.index(s) for s in ("u", "v", "w", "p", "q", "r", "z")}
    u, v, w = X[..., i["u"]], X[..., i["v"]], X[..., i["w"]]
    V = np.sqrt(u * u + v * v + w * w)
    with np.errstate(invalid="ignore", divide="ignore"):
        beta = np.arcsin(np.clip(v / V, -1.0, 1.0))
    return np.stack([V, np.arctan2(w, u), beta, X[..., i["p"]], X[..., i["q"]], X[..., i["r"]],
                     -(X[..., i["z"]] - z_trim)], axis=-1)


@dataclass(frozen=True)
class FlightEnvelope:
    """The envelope about a trim (module docstring); half-widths in SI."""

    x_trim: np.ndarray
    u_trim: np.ndarray
    state_names: tuple[str, ...]
    speed_mps: float = 100.0
    alpha_rad: float = 5 * DEG
    beta_rad: float = 3 * DEG
    p_rad_s: float = 90 * DEG
    qr_rad_s: float = 40 * DEG
    altitude_m: float = 2000.0
    theta_max_rad: float = 60 * DEG
    fin_rad: float = 5 * DEG
    #: absolute bounds (lo (7,), hi (7,)) of the flow variables instead of the half-widths
    flow_abs: tuple[np.ndarray, np.ndarray] | None = None
    #: bending-state bounds {name: (lo, hi)}: their widths, and checked (a model's guarded envelope)
    eta_bounds: dict[str, tuple[float, float]] | None = None
    source: str = "issue 18 widths about the trim"

    @classmethod
    def about_trim(cls, dyn: Any) -> FlightEnvelope:
        x0, u0 = (np.asarray(a, dtype=float).copy() for a in dyn.trim)
        return cls(x0, u0, tuple(dyn.state_names))

    @classmethod
    def from_stored(cls, stored: dict[str, Any], dyn: Any, altitude_m: float, source: str) -> FlightEnvelope:
        """The envelope an envelope-form model file stores (header ``envelope``: ``flow``,
        ``inputs``, ``states`` bounds in SI), about ``dyn``'s trim: V, alpha, beta, p, q, r and
        the altitude (h - ``altitude_m`` = -(z - z_trim)) absolute, the fins as trim +- the stored
        half-range, theta's bound, the bending states' bounds (checked)."""
        x0, u0 = (np.asarray(a, dtype=float).copy() for a in dyn.trim)
        fl = stored["flow"]
        lo = np.array([fl[v]["min"] for v in ("V", "alpha", "beta", "p", "q", "r", "h")], dtype=float)
        hi = np.array([fl[v]["max"] for v in ("V", "alpha", "beta", "p", "q", "r", "h")], dtype=float)
        lo[6] -= altitude_m
        hi[6] -= altitude_m
        fins = stored.get("inputs", {})
        half = [0.5 * (b["max"] - b["min"]) for b in fins.values()]
        th = stored.get("states", {}).get("theta", {"max": 60 * DEG})
        eta = {v: (float(fl[v]["min"]), float(fl[v]["max"])) for v in ("eta1", "eta2", "eta1dot", "eta2dot")
               if v in fl}
        return cls(x0, u0, tuple(dyn.state_names), fin_rad=float(min(half)) if half else 5 * DEG,
                   theta_max_rad=float(th["max"]), flow_abs=(lo, hi), eta_bounds=eta, source=source)

    def flow_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.flow_abs is not None:
            return self.flow_abs[0].copy(), self.flow_abs[1].copy()
        c = flow_variables(self.x_trim, list(self.state_names), float(self._z_trim))
        half = np.array([self.speed_mps, self.alpha_rad, self.beta_rad, self.p_rad_s, self.qr_rad_s,
                         self.qr_rad_s, self.altitude_m])
        lo, hi = c - half, c + half
        lo[2:6], hi[2:6] = -half[2:6], half[2:6]          # beta and the rates: about 0
        return lo, hi

    @property
    def _z_trim(self) -> float:
        return float(self.x_trim[list(self.state_names).index("z")])

    def widths(self) -> np.ndarray:
        """Envelope width of every state (n,) (module docstring)."""
        lo, hi = self.flow_bounds()
        Vl, Vh, al, ah, bm = lo[0], hi[0], lo[1], hi[1], hi[2]
        w = {"u": Vh * math.cos(al) - Vl * math.cos(ah) * math.cos(bm), "v": 2 * Vh * math.sin(bm),
             "w": Vh * math.sin(ah) - Vl * math.sin(al) * math.cos(bm), "p": hi[3] - lo[3],
             "q": hi[4] - lo[4], "r": hi[5] - lo[5], "x": 2 * self.altitude_m, "y": 2 * self.altitude_m,
             "z": 2 * self.altitude_m, "phi": 2 * math.pi, "theta": 2 * self.theta_max_rad,
             "psi": 2 * math.pi}
        w.update(dict(zip(("eta1", "eta2", "eta1dot", "eta2dot"), ETA_WIDTHS)))
        w.update({v: b[1] - b[0] for v, b in (self.eta_bounds or {}).items()})
        missing = [s for s in self.state_names if s not in w]
        if missing:
            raise ValueError(f"envelope: no width for the states {missing}")
        return np.array([w[s] for s in self.state_names], dtype=float)

    def check_names(self) -> tuple[str, ...]:
        """The names of :meth:`outside`'s columns."""
        return FLOW_NAMES + ("theta", "fins") + tuple(self.eta_bounds or {})

    def outside(self, X: np.ndarray, fins: np.ndarray) -> np.ndarray:
        """(K, 7 + 1 + 1 (+ bending)) bool: each flow variable, theta, any fin, (each bending
        state) outside."""
        lo, hi = self.flow_bounds()
        names = list(self.state_names)
        W = flow_variables(X, names, self._z_trim)
        out_w = (W < lo) | (W > hi) | ~np.isfinite(W)
        th = X[..., names.index("theta")]
        out_t = ~(np.abs(th) <= self.theta_max_rad)
        out_f = np.any(~(np.abs(fins - self.u_trim) <= self.fin_rad + _FIN_TOL), axis=-1)
        cols = [out_w, out_t[..., None], out_f[..., None]]
        for v, (a, b) in (self.eta_bounds or {}).items():
            e = X[..., names.index(v)]
            cols.append(~((e >= a) & (e <= b))[..., None])
        return np.concatenate(cols, axis=-1)

    def inside(self, X: np.ndarray, fins: np.ndarray) -> np.ndarray:
        return np.asarray(~self.outside(X, fins).any(axis=-1))


def _moving_metrics(e16: np.ndarray, moving: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    if not moving.any():
        return {"eq16_mean": 0.0, "eq16_max": 0.0, "eq16_max_state": None, "moving": []}
    em = e16[:, moving]
    per = em.max(axis=0)
    mv = [names[int(i)] for i in np.flatnonzero(moving)]
    return {"eq16_mean": float(em.mean()), "eq16_max": float(per.max()),
            "eq16_max_state": mv[int(np.argmax(per))], "moving": mv,
            "eq16_max_per_state": {s: float(v) for s, v in zip(mv, per)}}


def score(x_ref: np.ndarray, fins_ref: np.ndarray, x_rom: np.ndarray, env: FlightEnvelope,
          dt_s: float) -> dict[str, Any]:
    """The suite's metrics of one manoeuvre (module docstring). ``x_ref`` (K+1, n) and
    ``fins_ref`` (K+1, m) of the reference, ``x_rom`` (K+1, n) of the model under test. A model
    that went non-finite inside the counted window scores inf (``rom_diverged``)."""
    names = list(env.state_names)
    widths = env.widths()
    out_v = env.outside(x_ref, fins_ref)
    ins = ~out_v.any(axis=1)
    K1 = x_ref.shape[0]
    first = int(np.argmin(ins)) if not ins.all() else K1
    n = max(first, 1)
    Xr, Xm = x_ref[:n], x_rom[:n]
    res: dict[str, Any] = {
        "left_envelope_s": float(np.count_nonzero(~ins) * dt_s),
        "first_exit_s": float(first * dt_s) if first < K1 else None,
        "exit_variables": [env.check_names()[int(j)] for j in np.flatnonzero(out_v[first])]
        if first < K1 else [],
        "counted_s": float((n - 1) * dt_s)}
    if not np.all(np.isfinite(Xm)):
        bad = int(np.argmax(~np.all(np.isfinite(Xm), axis=1)))
        inf = math.inf
        res.update({"rom_diverged": True, "rom_diverged_s": float(bad * dt_s), "eq16_mean": inf,
                    "eq16_max": inf, "eq16_mean_strict": inf, "eq16_max_strict": inf,
                    "range_norm_max": inf, "eq16_max_state": None, "range_norm_state": None})
        return res
    e16 = normalized_error(Xr, Xm)
    head = _moving_metrics(e16, moving(Xr, widths, MOVING_HEADLINE), names)
    strict = _moving_metrics(e16, moving(Xr, widths, MOVING_STRICT), names)
    rn = np.abs(Xr - Xm).max(axis=0) / widths
    res.update({"rom_diverged": False, **head,
                "eq16_mean_strict": strict["eq16_mean"], "eq16_max_strict": strict["eq16_max"],
                "eq16_max_state_strict": strict["eq16_max_state"], "moving_strict": strict["moving"],
                "range_norm_max": float(rn.max()), "range_norm_state": names[int(np.argmax(rn))],
                "range_norm_per_state": {s: float(v) for s, v in zip(names, rn)}})
    return res


def moving(x_ref: np.ndarray, widths: np.ndarray, k: float = MOVING_HEADLINE) -> np.ndarray:
    """(n,) bool: the states whose reference trace ``x_ref`` (T, n) moves by more than ``k`` times
    their envelope width ``widths`` (n,): max_t |x_ref(t) - x_ref(0)| > k width (module docstring)."""
    x = np.asarray(x_ref, dtype=float)
    return np.abs(x - x[0]).max(axis=0) > k * np.asarray(widths, dtype=float)


def model_envelope(model: str | Path | None = None, dyn: Any = None, source: str | None = None) -> FlightEnvelope:
    """The flight envelope a model file stores (an envelope-form model: :meth:`FlightEnvelope.from_stored`
    about its trim), else the issue's envelope about its trim (:meth:`FlightEnvelope.about_trim`).
    ``model``: the file (None: the shipped default model); ``dyn``: its dynamics if loaded already
    (else loaded without compiling: only its trim and names are used)."""
    from ..rom.model_file import default_model_path, read_header
    from .dynamics import load_dynamics
    path = Path(model) if model is not None else Path(default_model_path())
    if dyn is None:
        dyn = load_dynamics({"kind": "rom", "model_path": str(path), "compiled": False})
    stored = read_header(path).get("envelope")
    if isinstance(stored, dict) and "flow" in stored:
        # the trim altitude h0 - z_trim places the stored altitude bounds (the widths do not use
        # it); h0 the plant's (a reference plant's attribute, a ROM's plant spec), else the IC3X's
        h0 = getattr(getattr(dyn, "plant", None), "altitude_m", None)
        if h0 is None:
            h0 = (getattr(dyn, "plant_spec", None) or {}).get("args", {}).get("altitude_m", 25000.0)
        return FlightEnvelope.from_stored(stored, dyn, float(h0) - float(dyn.trim[0][8]),
                                          source or f"stored in {path.name}")
    return FlightEnvelope.about_trim(dyn)


def envelope_samples(env: FlightEnvelope, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` Latin-hypercube points (the project's sampling, :mod:`sampling.lhs`) over the whole
    envelope, as states X (n, states) and fins U (n, m): V, alpha, beta, p, q, r, altitude in the
    envelope's box, phi and psi over +-180 deg, theta over +-60 deg, the bending states over the
    trim +- half their width (or their stored bounds), every fin over trim +- the envelope's fin
    range; x = y = 0 (they enter no rate)."""
    from ..plants.base import SampleBox
    from ..sampling.lhs import latin_hypercube
    names = list(env.state_names)
    lo, hi = env.flow_bounds()
    eta = [s for s in ("eta1", "eta2", "eta1dot", "eta2dot") if s in names]
    ew = dict(zip(("eta1", "eta2", "eta1dot", "eta2dot"), ETA_WIDTHS))
    eb = env.eta_bounds or {}
    et = np.array([0.5 * sum(eb[s]) if s in eb else env.x_trim[names.index(s)] for s in eta])
    ehalf = np.array([0.5 * (eb[s][1] - eb[s][0]) if s in eb else ew[s] / 2 for s in eta])
    m = env.u_trim.size
    blo = np.concatenate([lo, [-math.pi, -env.theta_max_rad, -math.pi], et - ehalf, env.u_trim - env.fin_rad])
    bhi = np.concatenate([hi, [math.pi, env.theta_max_rad, math.pi], et + ehalf, env.u_trim + env.fin_rad])
    bnames = FLOW_NAMES + ("phi", "theta", "psi") + tuple(eta) + tuple(f"fin{j + 1}" for j in range(m))
    Z = latin_hypercube(SampleBox(bnames, blo, bhi), int(n), int(seed))
    V, al, be = Z[:, 0], Z[:, 1], Z[:, 2]
    X = np.zeros((Z.shape[0], len(names)))
    X[:] = env.x_trim
    cols = {"u": V * np.cos(al) * np.cos(be), "v": V * np.sin(be), "w": V * np.sin(al) * np.cos(be),
            "p": Z[:, 3], "q": Z[:, 4], "r": Z[:, 5], "z": env.x_trim[names.index("z")] - Z[:, 6],
            "x": 0.0, "y": 0.0, "phi": Z[:, 7], "theta": Z[:, 8], "psi": Z[:, 9]}
    for j, e in enumerate(eta):
        cols[e] = Z[:, 10 + j]
    for c, v in cols.items():
        X[:, names.index(c)] = v
    return X, Z[:, 10 + len(eta):]
