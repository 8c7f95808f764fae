"""Error metrics for ROM testing (paper section II.D, Figure 1) and time traces (eq. 16).

Definitions, per output column i of arrays of shape (N, q) (N samples or time steps, q outputs):

* RMSE_i  = sqrt(mean_k (y_ki - yhat_ki)^2), in the output's own unit.
* NRMSE_i = RMSE_i / (max_k y_ki - min_k y_ki): the RMSE divided by the range of the *true*
  output over the set. Where the true output is constant (range 0) the denominator is
  max_k |y_ki|, and where that is 0 too, 1 (the RMSE itself); ``normalizers`` reports which.
* L-infinity_i = max_k |y_ki - yhat_ki| (absolute, the output's unit); the normalised
  L-infinity divides it by the same denominator as NRMSE.
* Normalized error (eq. 16) of a trace: |x_ref(t) - x_rom(t)| / max_t |x_ref(t)|, per state.

No function here loops over samples; all accept any float arrays with matching shapes.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

__all__ = ["normalizers", "rmse", "nrmse", "linf", "normalized_linf", "normalized_error",
           "ErrorReport", "error_report"]


def _pair(y_true: np.ndarray, y_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(y_true, dtype=float)
    b = np.asarray(y_pred, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"metrics: y_true has shape {a.shape} but y_pred has {b.shape}")
    if a.ndim == 1:
        a, b = a[:, None], b[:, None]
    if a.ndim != 2 or a.shape[0] == 0:
        raise ValueError(f"metrics: expected (N, q) arrays with N >= 1, got {a.shape}")
    return a, b


def normalizers(y_true: np.ndarray) -> np.ndarray:
    """Denominator (q,) of NRMSE: range of each true output, else max |y|, else 1."""
    a = np.asarray(y_true, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    rng = a.max(axis=0) - a.min(axis=0)
    peak = np.abs(a).max(axis=0)
    return np.where(rng > 0, rng, np.where(peak > 0, peak, 1.0))


def rmse(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Root-mean-square error (q,) per output column."""
    a, b = _pair(y_true, y_pred)
    return np.sqrt(np.mean((a - b) ** 2, axis=0))


def nrmse(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """RMSE / range of the true output (q,), per output column (see module docstring)."""
    a, b = _pair(y_true, y_pred)
    return rmse(a, b) / normalizers(a)


def linf(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Largest absolute error (q,) per output column, in the output's unit."""
    a, b = _pair(y_true, y_pred)
    return np.abs(a - b).max(axis=0)


def normalized_linf(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """L-infinity error divided by the NRMSE denominator (q,)."""
    a, b = _pair(y_true, y_pred)
    return linf(a, b) / normalizers(a)


def normalized_error(x_ref: np.ndarray, x_rom: np.ndarray) -> np.ndarray:
    """Eq. 16: |x_ref - x_rom| / max_t |x_ref| for traces (T, n); returns (T, n).

    A state whose reference trace is identically 0 is normalised by 1 (absolute error).
    """
    a, b = _pair(x_ref, x_rom)
    peak = np.abs(a).max(axis=0)
    return np.abs(a - b) / np.where(peak > 0, peak, 1.0)


@dataclass
class ErrorReport:
    """Per-output test errors of a model on a sample set, with the output names."""

    names: tuple[str, ...]
    nrmse: np.ndarray
    linf: np.ndarray
    normalized_linf: np.ndarray
    n_samples: int
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def nrmse_max(self) -> float:
        return float(np.max(self.nrmse))

    @property
    def worst_output(self) -> str:
        return self.names[int(np.argmax(self.nrmse))]

    def to_dict(self) -> dict[str, Any]:
        return {"n_samples": int(self.n_samples),
                "nrmse_max": self.nrmse_max,
                "worst_output": self.worst_output,
                "nrmse": {n: float(v) for n, v in zip(self.names, self.nrmse)},
                "linf": {n: float(v) for n, v in zip(self.names, self.linf)},
                "normalized_linf": {n: float(v) for n, v in zip(self.names, self.normalized_linf)},
                **self.extra}


def error_report(names: Sequence[str], y_true: np.ndarray, y_pred: np.ndarray,
                 **extra: Any) -> ErrorReport:
    """NRMSE, L-infinity and normalised L-infinity per named output."""
    a, b = _pair(y_true, y_pred)
    if len(names) != a.shape[1]:
        raise ValueError(f"metrics: {len(names)} names for {a.shape[1]} outputs")
    return ErrorReport(tuple(names), nrmse(a, b), linf(a, b), normalized_linf(a, b),
                       a.shape[0], dict(extra))
