"""SVD and correlation (paper eqs. 9-13), truncation, compression, and the evaluable model.

Sample matrices S (q, s), one column per sample point:

* ``1step``: q = n state rates (eq. 13); prediction xdot = C d(x, u).
* ``2step_literal``: q = n (n + m), the entries of A and B (eq. 5, A row-major then B
  row-major) from point Jacobians; prediction xdot = A(x, u) x + B(x, u) u (eq. 1). For a
  nonlinear plant this is not f: for f = -k x^3, J x = -3 k x^3.
* ``2step_exact``: the same layout holding Abar, Bbar, the Jacobians averaged along the segment
  from a reference (x0, u0) to (x, u); prediction xdot = f(x0, u0) + Abar (x - x0) +
  Bbar (u - u0), which equals f exactly when Abar, Bbar are exact.

Fit (eqs. 9-12): the rows of S are divided by per-output scales (``output_scale``; 1 for the
paper's raw form), S = U Sigma V^T, R = (d d^T)^-1 d V_r for the r retained bases, and the model
coefficient matrix is C = U_r Sigma_r R_r^T (q, T) (scales multiplied back). ``d d^T`` and
``d S^T`` are accumulated in chunks (:class:`Gram`); R is solved by Cholesky with a small ridge on
the [-1, 1]-scaled basis, or by a streaming QR. Since least squares is linear in its right-hand
side and d V_r = (d S^T) U_r Sigma_r^-1, one solve gives every order (leading blocks) and every r.
Without truncation C is the direct least-squares fit of S on d.

Compression (section III.E): drop the columns of C whose largest |C_ij| / scale_i is below a
tolerance; the model keeps the active terms only.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Literal, Sequence

import numpy as np

from ..plants.base import SampleBox
from ..util.aot import compiled_choice
from .basis import BasisKind, EvaluatorMode, PolynomialBasis, TermEvaluator, as_basis_kind, as_evaluator_mode, \
    to_monomial

__all__ = ["FORMS", "SOLVERS", "Solver", "sample_matrix", "fit_dense", "Gram", "SvdSolution", "solve_svd_rom",
           "compress", "RomModel", "predict_rates"]

FORMS = ("1step", "2step_literal", "2step_exact")
Form = Literal["1step", "2step_literal", "2step_exact"]
#: How :class:`Gram` accumulates and solves (see its docstring).
Solver = Literal["cholesky", "qr"]
SOLVERS: tuple[Solver, ...] = ("cholesky", "qr")


def _check_form(form: str) -> str:
    if form not in FORMS:
        raise ValueError(f"form: must be one of {FORMS}, got {form!r}")
    return form


def n_outputs(form: str, n: int, m: int) -> int:
    """Rows q of the sample matrix of ``form`` for n states and m inputs."""
    return n if _check_form(form) == "1step" else n * (n + m)


def sample_matrix(form: str, Xdot: np.ndarray | None = None, A: np.ndarray | None = None,
                  B: np.ndarray | None = None) -> np.ndarray:
    """Sample matrix S (q, s): state rates (eq. 13) or the entries of A and B (eq. 5).

    ``Xdot`` (s, n) for ``1step``; ``A`` (s, n, n), ``B`` (s, n, m) otherwise.
    """
    if _check_form(form) == "1step":
        if Xdot is None:
            raise ValueError("sample_matrix: 1step needs Xdot (s, n)")
        return np.ascontiguousarray(np.asarray(Xdot, dtype=float).T)
    if A is None or B is None:
        raise ValueError(f"sample_matrix: {form} needs A (s, n, n) and B (s, n, m)")
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    s = A.shape[0]
    return np.ascontiguousarray(np.concatenate([A.reshape(s, -1), B.reshape(s, -1)], axis=1).T)


def fit_dense(S: np.ndarray, d: np.ndarray, r: int | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The paper's eqs. 9-12 literally, on dense arrays (small problems and tests).

    S (q, s) samples, d (T, s) sample point matrix; returns U (q, k), sigma (k,), R (T, r),
    C = U_r Sigma_r R^T (q, T), with R = (d d^T)^-1 d V_r by ``lstsq``.
    """
    U, sig, Vt = np.linalg.svd(np.asarray(S, dtype=float), full_matrices=False)
    k = int(np.count_nonzero(sig > sig[0] * max(S.shape) * np.finfo(float).eps)) if sig.size else 0
    r = k if r is None else min(int(r), k)
    R = np.linalg.lstsq(np.asarray(d, dtype=float).T, Vt[:r].T, rcond=None)[0]      # d^T R = V
    C = (U[:, :r] * sig[:r]) @ R.T
    return U, sig, R, C


class Gram:
    """Chunked accumulation of G = d d^T (T, T) and H = d Y (T, q) over sample points.

    ``Y`` (s, q) are the sample-matrix columns as rows (S^T). ``solver="cholesky"`` keeps G and H
    (additive); ``solver="qr"`` keeps the triangular factor of the streamed QR of [d^T | Y]
    (Householder, stable, slower). Adding samples later only processes the new ones.
    """

    def __init__(self, basis: PolynomialBasis, n_outputs: int,
                 solver: Solver = "cholesky", chunk_size: int = 4096) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"solver: must be 'cholesky' or 'qr', got {solver!r}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size: must be >= 1, got {chunk_size}")
        self.basis = basis
        self.solver = solver
        self.chunk_size = int(chunk_size)
        T = basis.n_terms
        self.q = int(n_outputs)
        self.n_samples = 0
        if solver == "cholesky":
            self.G = np.zeros((T, T))
            self.H = np.zeros((T, self.q))
        else:
            self.Rqr = np.zeros((0, T + self.q))

    def add(self, Z: np.ndarray, Y: np.ndarray) -> None:
        """Add sample points Z (s, d) in [-1, 1] coordinates with outputs Y (s, q)."""
        Z = np.asarray(Z, dtype=float)
        Y = np.asarray(Y, dtype=float)
        if Y.ndim != 2 or Y.shape != (Z.shape[0], self.q):
            raise ValueError(f"Gram.add: Y must have shape ({Z.shape[0]}, {self.q}), got {Y.shape}")
        import scipy.linalg as sla            # the fit only: loading a model needs no scipy
        for s in range(0, Z.shape[0], self.chunk_size):
            F = self.basis.features_T(Z[s:s + self.chunk_size])      # (T, k)
            Yc = Y[s:s + self.chunk_size]
            if self.solver == "cholesky":
                self.G += F @ F.T
                self.H += F @ Yc
            else:
                M = np.vstack([self.Rqr, np.hstack([F.T, Yc])])
                self.Rqr = sla.qr(M, mode="r", overwrite_a=True, check_finite=False)[0][
                    :min(M.shape)]
            self.n_samples += F.shape[1]

    def solve(self, n_terms: int, ridge: float = 1e-12) -> tuple[np.ndarray, dict[str, Any]]:
        """Least-squares W (n_terms, q) of d[:n_terms]^T W = Y (leading terms of the basis).

        Cholesky: (G + lambda I) W = H with lambda = ridge * trace(G) / T of the whole basis (so
        every order sees the same lambda); falls back to an eigen-decomposition pseudo-inverse
        when G is not positive definite. Returns W and info (solver, ridge, condition estimate).
        """
        import scipy.linalg as sla            # the fit only: loading a model needs no scipy
        T = int(n_terms)
        if self.n_samples == 0:
            raise ValueError("Gram.solve: no samples added")
        info: dict[str, Any] = {"solver": self.solver, "n_samples": self.n_samples}
        if self.solver == "cholesky":
            G = self.G[:T, :T]
            lam = float(ridge) * float(np.trace(self.G)) / self.G.shape[0]
            info["ridge_lambda"] = lam
            Greg = G + lam * np.eye(T)
            try:
                cf = sla.cho_factor(Greg, lower=True, check_finite=False)
                W = sla.cho_solve(cf, self.H[:T], check_finite=False)
                dg = np.diag(cf[0])
                info["cond_estimate"] = float((dg.max() / dg.min()) ** 2)
            except np.linalg.LinAlgError:
                w, Q = np.linalg.eigh(Greg)
                keep = w > w.max() * T * np.finfo(float).eps
                W = (Q[:, keep] / w[keep]) @ (Q[:, keep].T @ self.H[:T])
                info["fallback"] = "eigh"
                info["rank"] = int(keep.sum())
                info["cond_estimate"] = float(w.max() / max(w[keep].min(), 1e-300))
            return W, info
        R = self.Rqr
        if R.shape[0] < T:
            raise ValueError(f"Gram.solve: {self.n_samples} samples for {T} terms (QR needs s >= T)")
        R11 = R[:T, :T]
        R12 = R[:T, self.basis.n_terms:]
        dg = np.abs(np.diag(R11))
        info["cond_estimate"] = float(dg.max() / max(dg.min(), 1e-300))
        if dg.min() > dg.max() * T * np.finfo(float).eps:
            W = sla.solve_triangular(R11, R12, check_finite=False)
        else:
            W = np.linalg.lstsq(R11, R12, rcond=None)[0]
            info["fallback"] = "lstsq"
        return W, info


@dataclass
class SvdSolution:
    """SVD of the (scaled) sample matrix and the per-order least-squares fits."""

    U: np.ndarray                 # (q, k) left singular vectors of diag(1/scale) S
    sigma: np.ndarray             # (k,) singular values, descending
    scale: np.ndarray             # (q,) output scales
    rank: int                     # numerical rank of S
    fits: dict[int, np.ndarray] = field(default_factory=dict)   # n_terms -> W (T', q) scaled
    info: dict[int, dict[str, Any]] = field(default_factory=dict)

    def coefficients(self, n_terms: int, r: int | None = None) -> np.ndarray:
        """C = diag(scale) U_r Sigma_r R_r^T (q, n_terms), R_r = (d d^T)^-1 d V_r (eqs. 10-12).

        ``r`` None (or above the rank) keeps every basis with a nonzero singular value.
        """
        W = self.fits[int(n_terms)]
        r = self.rank if r is None else max(1, min(int(r), self.rank))
        Ur, sr = self.U[:, :r], self.sigma[:r]
        R = (W @ Ur) / sr                    # d V_r = (d S^T) U_r / sigma_r, solved: (T', r)
        return self.scale[:, None] * ((Ur * sr) @ R.T)


def solve_svd_rom(S: np.ndarray, gram: Gram, orders: Iterable[int], *,
                  output_scale: np.ndarray | None = None, ridge: float = 1e-12,
                  columns: slice | None = None) -> SvdSolution:
    """SVD of S (q, s) (eq. 9) and least squares for each order's leading block (eqs. 10-11).

    ``gram`` holds d d^T and d S^T of the same samples (``columns`` selects this S's outputs from
    a Gram shared by several sample matrices). ``output_scale`` (q,) divides the rows of S first.
    """
    S = np.asarray(S, dtype=float)
    q = S.shape[0]
    scale = np.ones(q) if output_scale is None else np.asarray(output_scale, dtype=float)
    if scale.shape != (q,) or not np.all(scale > 0):
        raise ValueError(f"output_scale: need {q} positive values, got shape {scale.shape}")
    U, sig, _ = np.linalg.svd(S / scale[:, None], full_matrices=False)
    rank = int(np.count_nonzero(sig > sig[0] * max(S.shape) * np.finfo(float).eps)) \
        if sig.size and sig[0] > 0 else 0
    sol = SvdSolution(U=U, sigma=sig, scale=scale, rank=max(rank, 1))
    cols = columns if columns is not None else slice(0, q)
    for p in sorted(set(int(o) for o in orders)):
        T = gram.basis.n_terms_of_order(p)
        W, info = gram.solve(T, ridge)
        sol.fits[T] = W[:, cols] / scale
        sol.info[T] = info
    return sol


def compress(C: np.ndarray, tol: float, scale: np.ndarray | None = None) -> np.ndarray:
    """Boolean mask (T,) of the columns of C kept: max_i |C_ij| / scale_i >= tol.

    ``tol`` 0 keeps every column; ``scale`` (q,) defaults to 1 (the paper's absolute form).
    """
    if not (np.isfinite(tol) and tol >= 0):
        raise ValueError(f"compression_tol: must be a number >= 0, got {tol!r}")
    C = np.asarray(C, dtype=float)
    sc = np.ones(C.shape[0]) if scale is None else np.asarray(scale, dtype=float)
    if tol == 0:
        return np.ones(C.shape[1], dtype=bool)
    return np.max(np.abs(C) / sc[:, None], axis=0) >= tol


def predict_rates(form: str, M: np.ndarray, X: np.ndarray, U: np.ndarray,
                  x0: np.ndarray | None = None, u0: np.ndarray | None = None,
                  f0: np.ndarray | None = None) -> np.ndarray:
    """State rates (N, n) from predicted sample-matrix columns M (q, N) of ``form``."""
    X = np.asarray(X, dtype=float)
    U = np.asarray(U, dtype=float)
    N, n = X.shape
    m = U.shape[1]
    if _check_form(form) == "1step":
        return M.T.copy()
    A = M[:n * n].reshape(n, n, N)
    B = M[n * n:].reshape(n, m, N)
    if form == "2step_literal":
        return np.einsum("ijk,kj->ki", A, X) + np.einsum("ijk,kj->ki", B, U)
    if x0 is None or u0 is None or f0 is None:
        raise ValueError("predict_rates: form 2step_exact needs the reference x0, u0 and f0")
    return (f0[None, :] + np.einsum("ijk,kj->ki", A, X - x0) + np.einsum("ijk,kj->ki", B, U - u0))


class RomModel:
    """A trained SVD ROM: names, units, training box, coefficients and fast evaluation.

    Built by the training loop or :func:`hsv_rom_sim.rom.model_file.load_model`. ``coef``
    (q, n_active) multiplies the active terms ``terms`` (indices into the complete basis of
    ``order`` in the polynomial inputs); rows follow the paper's sample-matrix layout.
    """

    #: State rates (n,) at one state x (n,) and input u (m,): the single-point fast path, built
    #: per instance by ``_build_eval`` (numpy closures over bound buffers, or one compiled call).
    rate: Callable[[np.ndarray, np.ndarray], np.ndarray]
    #: The file a model was read from and its header (set by ``model_file.load_model`` only).
    path: Path
    header: dict[str, Any]

    def __init__(self, *, plant_id: str, plant_spec: dict[str, Any], state_names: Sequence[str],
                 state_units: Sequence[str], input_names: Sequence[str],
                 input_units: Sequence[str], modal_state_names: Sequence[str], box: SampleBox,
                 form: str, basis_kind: str, order: int, poly_inputs: Sequence[str],
                 terms: np.ndarray, coef: np.ndarray, rank: int | None = None,
                 compression_tol: float = 0.0, output_scale: np.ndarray | None = None,
                 reference: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
                 trim: tuple[np.ndarray, np.ndarray] | None = None,
                 metrics: dict[str, Any] | None = None, info: dict[str, Any] | None = None,
                 evaluator_mode: str = "auto", compiled: bool | str | None = None) -> None:
        self.plant_id = str(plant_id)
        self.plant_spec = dict(plant_spec)
        self.state_names = tuple(state_names)
        self.state_units = tuple(state_units)
        self.input_names = tuple(input_names)
        self.input_units = tuple(input_units)
        self.modal_state_names = tuple(modal_state_names)
        self.box = box
        self.form = _check_form(form)
        self.basis_kind: BasisKind = as_basis_kind(basis_kind)
        self.order = int(order)
        self.poly_inputs = tuple(poly_inputs)
        self.rank = None if rank is None else int(rank)
        self.compression_tol = float(compression_tol)
        self.metrics = dict(metrics or {})
        self.info = dict(info or {})
        n, m = len(self.state_names), len(self.input_names)
        self.n_states, self.n_inputs = n, m
        if box.names != self.state_names + self.input_names:
            raise ValueError("model: box must be over state_names + input_names in that order")
        self.basis = PolynomialBasis(len(self.poly_inputs), self.order, self.basis_kind)
        self.terms = np.asarray(terms, dtype=np.int64)
        self.coef = np.ascontiguousarray(np.asarray(coef, dtype=float))
        q = n_outputs(self.form, n, m)
        if self.coef.shape != (q, self.terms.size):
            raise ValueError(f"model: coef must have shape ({q}, {self.terms.size}) for form "
                             f"{self.form}, got {self.coef.shape}")
        self.output_scale = np.ones(q) if output_scale is None else np.asarray(output_scale, float)
        if reference is not None:
            self.x0, self.u0, self.f0 = (np.asarray(a, dtype=float).copy() for a in reference)
        else:
            self.x0, self.u0, self.f0 = np.zeros(n), np.zeros(m), np.zeros(n)
        self.trim = None if trim is None else tuple(np.asarray(a, dtype=float).copy() for a in trim)
        self._evaluator_mode = evaluator_mode
        self._want_compiled = compiled
        self._build_eval()

    # --- evaluation tables (rebuilt after unpickling) --------------------------------------
    _EVAL_KEYS = ("evaluator", "point_evaluator", "_Ce", "rate", "rate_numpy", "_batch_chunk",
                  "compiled")

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k not in self._EVAL_KEYS}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._build_eval()

    def _build_eval(self) -> None:
        n, m = self.n_states, self.n_inputs
        q = n_outputs(self.form, n, m)
        names = self.state_names + self.input_names
        self.poly_index = np.array([names.index(v) for v in self.poly_inputs], dtype=np.intp)
        self.poly_box = self.box.subset(self.poly_inputs)
        center = self.poly_box.center.copy()
        inv_hw = 1.0 / self.poly_box.half_width
        self._center, self._inv_hw = center, inv_hw
        mode: EvaluatorMode
        if self._evaluator_mode == "auto":
            mode = "factors" if self.terms.size < 0.6 * self.basis.n_terms else "recurrence"
        else:
            mode = as_evaluator_mode(self._evaluator_mode)
        self.evaluator: TermEvaluator = self.basis.evaluator(self.terms, mode)
        Ce = np.zeros((q, self.evaluator.n_features))
        Ce[:, self.evaluator.positions] = self.coef
        perm = np.arange(q)
        if self.form != "1step":
            # rows reordered so that M reshapes to [A_i, B_i] per state row i: (n, n + m)
            perm = np.concatenate([np.r_[i * n:(i + 1) * n, n * n + i * m:n * n + (i + 1) * m]
                                   for i in range(n)])
            Ce = Ce[perm]
        self._Ce = Ce = np.ascontiguousarray(Ce)
        self._batch_chunk = 2048
        # --- the single-point fast path: every buffer, view and index table bound once --------
        # Evaluated in monomials of z (the same polynomial, converted exactly at load), which
        # saves the Legendre table product per call.
        mono_terms, mono_coef = to_monomial(self.basis, self.terms, self.coef)
        mbasis = PolynomialBasis(self.basis.n_vars, self.order, "monomial")
        pev = mbasis.evaluator(mono_terms, mode)
        self.point_evaluator = pev
        Cp = np.zeros((q, pev.n_features))
        Cp[:, pev.positions] = mono_coef
        if self.form != "1step":
            Cp = Cp[perm]
        Cp = np.ascontiguousarray(Cp)
        z, kernel = pev.point_kernel()
        dot, subtract, concatenate, mult, take = np.dot, np.subtract, np.concatenate, np.multiply, np.take
        # z = P [x; u; 1]: selection, centring and scaling to [-1, 1] in one product
        P = np.zeros((self.poly_index.size, n + m + 1))
        P[np.arange(self.poly_index.size), self.poly_index] = inv_hw
        P[:, -1] = -center * inv_hw
        w1 = np.empty(n + m + 1)
        w1[-1] = 1.0
        w = w1[:n + m]
        form, f0 = self.form, self.f0
        w0 = np.concatenate([self.x0, self.u0]) if form == "2step_exact" else np.zeros(n + m)
        self._w0 = w0
        M = np.empty(q)
        dw = np.empty(n + m)
        empty = np.empty
        inline = form == "1step" and pev.mode == "factors" and pev.factor_index.shape[0] >= 2
        if inline:
            rows = pev._pw_rows
            pairs = [(rows[k - 1], rows[k]) for k in range(2, len(rows))]
            tab = pev._table_flat
            fidx, g, feat = pev.factor_index, pev._gather, pev._feat
            g0, g1 = g[0], g[1]
            grest = [g[k] for k in range(2, g.shape[0])]

            def rate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                """State rates (n,) at one state x (n,) and input u (m,): the single-point fast
                path (precomputed index tables and buffers; the result is the only allocation)."""
                concatenate((x, u), out=w)
                dot(P, w1, out=z)
                for a, b in pairs:
                    mult(a, z, out=b)
                take(tab, fidx, out=g, mode="clip")
                mult(g0, g1, out=feat)
                for row in grest:
                    mult(feat, row, out=feat)
                return Cp @ feat
        elif form == "1step":
            def rate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                """State rates (n,) at one state x (n,) and input u (m,): the single-point fast
                path (precomputed index tables and buffers; the result is the only allocation)."""
                concatenate((x, u), out=w)
                dot(P, w1, out=z)
                return Cp @ kernel()
        else:
            AB = M.reshape(n, n + m)                     # [A_i, B_i] per state row i, a view of M

            def rate(x: np.ndarray, u: np.ndarray) -> np.ndarray:
                """State rates (n,) at one state x (n,) and input u (m,): the single-point fast
                path (precomputed index tables and buffers; the result is the only allocation)."""
                concatenate((x, u), out=w)
                dot(P, w1, out=z)
                dot(Cp, kernel(), out=M)
                subtract(w, w0, out=dw)
                out = empty(n)
                dot(AB, dw, out=out)
                out += f0
                return out

        self.rate_numpy = rate
        self.rate = rate
        #: the compiled-rate record (rom/kernels.py's protocol), or None: the numpy path serves
        self.compiled: Any = None
        #: the ahead-of-time build the compiled calls go through (util/aot.py), or None: numba's
        self.kernels: Any = None
        want = getattr(self, "_want_compiled", None)
        use, aot = compiled_choice(want) if form == "1step" else (False, None)
        if use:
            # one compiled call instead of ~8 numpy calls (rom/kernels.py); same monomial form
            from .records import poly_rate
            rec = poly_rate(self.poly_index, center, inv_hw, mbasis.exponents[mono_terms], mono_coef)
            #: state rates (n,) at one state x (n,) and input u (m,): one compiled call
            rate_compiled: Callable[[np.ndarray, np.ndarray], np.ndarray]
            if aot is not None and aot.supports(rec):
                self.kernels = aot
                rate_compiled = functools.partial(aot.rate_point, tuple(rec))
            else:
                from .kernels import poly_rate_bound
                rate_compiled = poly_rate_bound(rec)
            rate_compiled(np.zeros(n), np.zeros(m))          # compile, or load from the cache, now
            self.compiled = rec
            self.rate = rate_compiled

    # --- shapes and names -------------------------------------------------------------------
    @property
    def n_active_terms(self) -> int:
        return int(self.terms.size)

    @property
    def coef_entries(self) -> int:
        return int(self.coef.size)

    # --- evaluation ---------------------------------------------------------------------------
    def rates(self, X: np.ndarray, U: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """State rates (N, n) for states X (N, n) and inputs U (N, m): the batched path.

        Evaluated in chunks of 2,048 points with buffers reused per chunk size, so it also
        serves N vehicles at once (Monte Carlo).
        """
        X = np.asarray(X, dtype=float)
        U = np.asarray(U, dtype=float)
        if X.ndim == 1:
            X = X[None]
        if U.ndim == 1:
            U = U[None]
        n, m = self.n_states, self.n_inputs
        if X.ndim != 2 or X.shape[1] != n or U.shape != (X.shape[0], m):
            raise ValueError(f"model: X must be (N, {n}) and U (N, {m}), got {X.shape} and {U.shape}")
        N = X.shape[0]
        res = np.empty((N, n)) if out is None else out
        W = np.concatenate([X, U], axis=1)
        for s in range(0, N, self._batch_chunk):
            Wc = W[s:s + self._batch_chunk]
            ZT = ((Wc[:, self.poly_index] - self._center) * self._inv_hw).T
            F = self.evaluator.batch_T(np.ascontiguousarray(ZT))
            M = self._Ce @ F                                       # (q', k)
            if self.form == "1step":
                res[s:s + Wc.shape[0]] = M.T
            else:
                k = Wc.shape[0]
                AB = M.reshape(n, n + m, k)
                dW = Wc - self._w0
                res[s:s + k] = np.einsum("ijk,kj->ki", AB, dW) + self.f0
        return res

    def state_matrices(self, X: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted A (N, n, n) and B (N, n, m) of a 2-step model (eq. 12)."""
        if self.form == "1step":
            raise ValueError("model: a 1step model predicts rates, not state matrices")
        X = np.atleast_2d(np.asarray(X, dtype=float))
        U = np.atleast_2d(np.asarray(U, dtype=float))
        W = np.concatenate([X, U], axis=1)
        ZT = ((W[:, self.poly_index] - self._center) * self._inv_hw).T
        F = self.evaluator.batch_T(np.ascontiguousarray(ZT))
        n, m = self.n_states, self.n_inputs
        AB = (self._Ce @ F).reshape(n, n + m, -1).transpose(2, 0, 1)
        return AB[:, :, :n].copy(), AB[:, :, n:].copy()

    def term_names(self) -> list[str]:
        """Names of the active terms, e.g. ``L2(w)*L1(q)``."""
        names = self.basis.term_names(self.poly_inputs)
        return [names[t] for t in self.terms]

    def summary(self) -> str:
        tm = self.metrics.get("test", {})
        return (f"{self.plant_id} {self.form} order {self.order} {self.basis_kind} in "
                f"{len(self.poly_inputs)} inputs, r={self.rank}, {self.n_active_terms}/"
                f"{self.basis.n_terms} terms, test NRMSE max {tm.get('nrmse_max', float('nan')):.3g}")

    def __repr__(self) -> str:
        return f"RomModel({self.summary()})"
