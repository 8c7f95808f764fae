"""``analyze plot``: PNG figures of a sim run (and a second run to compare), one per concern.

- ``rigid_states.png``  u v w [m/s], p q r [deg/s], x y z [m], phi theta psi [deg] (FRD/NED)
- ``modal_states.png``  eta1, eta2 [-] and their rates [1/s]
- ``fins.png``          fin commands (steps) and fin positions [deg], per fin
- ``errors.png``        eq. 16 normalized error per state (with a second run)
- ``step_timing.png``   the node's step timing from /diagnostics and the odometry intervals
Angles are shown in degrees (the user boundary); the data stay SI.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["plot_all", "plot_rigid_states", "plot_modal_states", "plot_fins", "plot_errors", "plot_step_timing"]

from ..util.units import RAD2DEG as _DEG
_RIGID = [("u", "m/s", 1.0), ("v", "m/s", 1.0), ("w", "m/s", 1.0),
          ("p", "deg/s", _DEG), ("q", "deg/s", _DEG), ("r", "deg/s", _DEG),
          ("x", "m", 1.0), ("y", "m", 1.0), ("z", "m", 1.0),
          ("phi", "deg", _DEG), ("theta", "deg", _DEG), ("psi", "deg", _DEG)]
_MODAL = [("eta1", "-", 1.0), ("eta2", "-", 1.0), ("eta1dot", "1/s", 1.0), ("eta2dot", "1/s", 1.0)]
_STYLES = [dict(color="C0", lw=1.4), dict(color="C3", lw=1.1, ls="--")]


def _plt():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def _label(run: Any, i: int) -> str:
    return f"{'AB'[i]}: {Path(run.path).name}"


def _states_figure(runs: Sequence[Any], spec, shape, title: str, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(*shape, figsize=(4.2 * shape[1], 2.6 * shape[0]), sharex=True, squeeze=False)
    for ax, (name, unit, scale) in zip(axes.flat, spec):
        for i, run in enumerate(runs):
            j = run.state_names.index(name)
            ax.plot(run.t, run.state[:, j] * scale, label=_label(run, i), **_STYLES[i % 2])
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False, style="sci", scilimits=(-3, 4))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes.flat[0].legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_rigid_states(runs: Sequence[Any], path: Path) -> Path:
    return _states_figure(runs, _RIGID, (4, 3), "Rigid-body states (body FRD, earth NED)", path)


def plot_modal_states(runs: Sequence[Any], path: Path) -> Path:
    return _states_figure(runs, _MODAL, (2, 2), "Elastic modal states", path)


def plot_fins(runs: Sequence[Any], path: Path) -> Path | None:
    plt = _plt()
    have = [r for r in runs if any(k.startswith(("fin_cmd.", "fin_state.")) for k in r.columns)]
    if not have:
        return None
    fins = sorted({k.split(".")[1] for r in have for k in r.columns
                   if k.startswith("fin_state.") or k.startswith("fin_cmd.")})[:8]
    ncol = 2
    nrow = int(np.ceil(len(fins) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(6.4 * ncol / 1.3, 2.8 * nrow), sharex=True, squeeze=False)
    for ax, fin in zip(axes.flat, fins):
        for i, run in enumerate(runs):
            st = _STYLES[i % 2]
            cmd = run.columns.get(f"fin_cmd.{fin}")
            pos = run.columns.get(f"fin_state.{fin}.position")
            if pos is not None:
                ax.plot(run.t, pos * _DEG, label=f"{'AB'[i]} position", **st)
            if cmd is not None:
                ax.step(run.t, cmd * _DEG, where="post", color=("k", "0.45")[i % 2], lw=1.2,
                        ls=(":", "-.")[i % 2], label=f"{'AB'[i]} command")
        ax.set_ylabel(f"{fin} [deg]")
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(fins):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    axes.flat[0].legend(loc="best", fontsize=8)
    fig.suptitle("Fin commands and positions")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_errors(comparison: Any, path: Path) -> Path:
    plt = _plt()
    names = [s.name for s in comparison.states]
    ncol = 4
    nrow = int(np.ceil(len(names) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 2.3 * nrow), sharex=True, squeeze=False)
    for j, (ax, s) in enumerate(zip(axes.flat, comparison.states)):
        ax.plot(comparison.t, comparison.error[:, j] * 100.0, color="C2", lw=1.0, label="eq. 16 error")
        if np.isfinite(s.max):
            ax.plot([s.t_max_s], [s.max * 100.0], "kv", ms=5, label=f"max {100 * s.max:.3g}%")
            ax.legend(loc="best", fontsize=7)
        ax.set_ylabel(f"{s.name} error [%]")
        if s.moving is False:            # reported, not judged (analysis/compare.py)
            ax.set_title("static: not judged", fontsize=7, color="0.4")
        ax.grid(True, alpha=0.3)
    for ax in axes.flat[len(names):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Normalized error (eq. 16): |x_A - x_B| / max|x_A|   A={Path(comparison.reference).name}, "
                 f"B={Path(comparison.test).name}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


_TIMING_WORDS = ("step", "late", "overrun", "missed", "rtf", "period", "jitter", "compute", "time")


def _unit_of(key: str) -> tuple[str, float]:
    k = key.lower()
    for suf, unit in (("_us", "us"), ("_ms", "ms"), ("_ns", "ns"), ("_s", "s"), ("_hz", "Hz")):
        if k.endswith(suf):
            return unit, 1.0
    return "-", 1.0


def plot_step_timing(runs: Sequence[Any], path: Path) -> Path:
    plt = _plt()
    keys: list[str] = []
    for r in runs:
        d = r.streams.get("diagnostics")
        for k in (d.names if d is not None else []):
            if not k.endswith("/level") and any(w in k.lower() for w in _TIMING_WORDS) and k not in keys:
                keys.append(k)
    keys = keys[:7]
    n = len(keys) + 1
    fig, axes = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
    ax = axes[0, 0]
    for i, run in enumerate(runs):
        if run.streams and run.log_ns.size > 1:   # a reference file has no record times
            d = np.diff(run.log_ns) * 1e-6
            ax.plot(run.t[1:], d, label=f"{'AB'[i]} odom log interval", **_STYLES[i % 2])
            ds = np.diff(run.t_ns) * 1e-6
            ax.plot(run.t[1:], ds, color=_STYLES[i % 2]["color"], alpha=0.4, lw=0.8,
                    label=f"{'AB'[i]} odom stamp interval")
    ax.set_ylabel("interval [ms]")
    ax.set_title("Odometry message intervals (log time = record time, stamp = sim time)", fontsize=9)
    ax.legend(loc="best", fontsize=7)
    ax.grid(True, alpha=0.3)
    for ax, key in zip(axes[1:, 0], keys):
        unit, scale = _unit_of(key)
        for i, run in enumerate(runs):
            d = run.streams.get("diagnostics")
            if d is None or key not in d.names:
                continue
            v = d.fields["values"][:, d.names.index(key)]
            td = (d.t_ns - run.t_ns[0]) * 1e-9      # at the diagnostics' own stamps
            ok = np.isfinite(v)
            ax.plot(td[ok], v[ok] * scale, marker=".", ms=3, label=f"{'AB'[i]}", **_STYLES[i % 2])
        ax.set_ylabel(f"[{unit}]")
        ax.set_title(key, fontsize=9)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    if not keys:
        axes[0, 0].text(0.01, 0.02, "no timing key-values on /diagnostics", transform=axes[0, 0].transAxes, fontsize=8)
    fig.suptitle("Node step timing")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_all(runs: Sequence[Any], out_dir: str | Path, comparison: Any = None) -> dict[str, str]:
    """Write every figure that the data allow; returns concern -> file path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    has_state = [r for r in runs if np.isfinite(r.state[:, :12]).any()]
    if has_state:
        files["rigid_states"] = str(plot_rigid_states(runs, out / "rigid_states.png"))
    if any(np.isfinite(r.state[:, 12:]).any() for r in runs):
        files["modal_states"] = str(plot_modal_states(runs, out / "modal_states.png"))
    p = plot_fins(runs, out / "fins.png")
    if p is not None:
        files["fins"] = str(p)
    if comparison is not None:
        files["errors"] = str(plot_errors(comparison, out / "errors.png"))
    files["step_timing"] = str(plot_step_timing(runs, out / "step_timing.png"))
    return files
