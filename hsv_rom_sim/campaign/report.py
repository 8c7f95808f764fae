"""Campaign outputs: runs.npz, JSON summary, plots and a markdown report, from streamed data.

Everything here reads only what a campaign keeps (campaign/store.py): per-run scalars of every
run (final state, peak deviation, exit flags), per-time statistics of the valid runs' traces
(count, sum, sum of squares, min, max) and the traces of the kept runs. Statistics use only runs
that stayed inside the training box and stayed finite; the runs that left it are counted and
listed (time of first exit, variables), never averaged in.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from ..util.fsio import atomic_write
from ..util.units import RAD2DEG
from .result import CampaignResult
from .sensitivity import Sensitivity, rank_sensitivity
from .store import remove_parts, save_runs

__all__ = ["summarize", "write_outputs", "plot_campaign", "time_series", "PERCENTILES"]

PERCENTILES = (5.0, 50.0, 95.0)
LONGITUDINAL = ("u", "w", "q", "theta", "z", "eta2", "eta2dot")
#: kept traces drawn in the spread plot (the others are in runs.npz)
PLOTTED_TRACES = 50


def _deg(name: str, unit: str) -> tuple[float, str]:
    if unit == "rad":
        return RAD2DEG, "deg"
    if unit == "rad/s":
        return RAD2DEG, "deg/s"
    return 1.0, unit


def _pct(a: np.ndarray) -> dict[str, float]:
    if a.size == 0:
        return {f"p{p:g}": float("nan") for p in PERCENTILES}
    return {f"p{p:g}": float(v) for p, v in zip(PERCENTILES, np.percentile(a, PERCENTILES))}


def _exit_counts(res: CampaignResult) -> dict[str, int]:
    """Runs whose first exit includes each envelope variable (variables with no exit left out)."""
    counts = res.exit_flags[res.runs.done & res.runs.left_box].sum(axis=0)
    return {name: int(c) for name, c in zip(res.exit_names, counts) if c}


def time_series(res: CampaignResult, name: str) -> dict[str, np.ndarray]:
    """Per-time statistics (T,) of state ``name`` over the valid runs, SI: mean, std, min, max."""
    j = res.state_names.index(name)
    st = res.stats["x"]
    return {"t": res.t, "mean": st.mean[:, j], "std": st.std[:, j], "min": st.min[:, j], "max": st.max[:, j]}


def sensitivity(res: CampaignResult) -> Sensitivity:
    """Rank correlation of every dispersed quantity with each state's peak deviation and final
    deviation from trim, over the valid runs (campaign/sensitivity.py)."""
    outcomes: dict[str, np.ndarray] = {}
    for j, name in enumerate(res.state_names):
        outcomes[f"peak {name}"] = res.runs.peak_abs_dev[:, j]
        outcomes[f"final {name}"] = res.runs.final_x[:, j] - res.x0[j]
    return rank_sensitivity(res.samples, outcomes, res.valid)


def summarize(res: CampaignResult, units: tuple[str, ...] | None = None) -> dict[str, Any]:
    """JSON-able summary; per-state statistics over valid runs only (from the per-run arrays)."""
    runs = res.runs
    valid = res.valid
    names = res.state_names
    units = units or ("",) * len(names)
    final = {}
    peaks = {}
    any_valid = bool(valid.any())
    for j, (name, unit) in enumerate(zip(names, units)):
        f, u = _deg(name, unit)
        fx, pk = runs.final_x[valid, j], runs.peak_abs_dev[valid, j]
        final[name] = {"unit": u, "mean": float(np.mean(fx) * f) if any_valid else float("nan"),
                       "std": float(np.std(fx) * f) if any_valid else float("nan"),
                       **{k: v * f for k, v in _pct(fx).items()}}
        peaks[name] = {"unit": u, **{k: v * f for k, v in _pct(pk).items()},
                       "max": float(pk.max() * f) if any_valid else float("nan")}
    left = np.flatnonzero(runs.done & runs.left_box)
    out: dict[str, Any] = {
        "runs": int(res.config.runs),
        "completed_runs": int(runs.done.sum()),
        "valid_runs": int(valid.sum()),
        "left_box_runs": int(left.size),
        "diverged_runs": int((runs.done & runs.diverged).sum()),
        "exit_counts_by_variable": _exit_counts(res),
        "first_exits": [{"run": int(i), "t_s": float(runs.first_exit_s[i]), "variables": res.exit_variables(int(i))}
                        for i in left[:200]],
        "final_state": final,
        "peak_abs_deviation_from_initial": peaks,
        "wall_s": res.wall_s,
        "runs_per_s": int(runs.done.sum()) / res.wall_s if res.wall_s > 0 else float("inf"),
        "seed": res.config.seed,
        "sampling": res.config.sampling,
        "step_rate_hz": res.config.step_rate_hz,
        "batch_size": res.config.batch_size,
        "batches": res.config.n_batches,
        "executor": res.info.get("executor", res.config.executor.type),
        "kept_traces": int(res.trace_rows.size),
        "dispersions": {d.name: {k: getattr(d, k) for k in ("dist", "mean", "sigma", "lo", "hi")}
                        for d in res.config.dispersions},
    }
    if res.samples:
        out["sensitivity"] = sensitivity(res).to_dict()
    if res.config.air:
        out["air"] = dict(res.config.air)
    if res.config.closed_loop:
        out["closed_loop"] = dict(res.config.closed_loop)
    else:
        out["maneuver"] = dict(res.config.maneuver)
    if res.config.sensors:
        out["sensors"] = dict(res.config.sensors)
    if res.reference is not None:
        out["reference_check"] = {k: v for k, v in res.reference.items() if k != "x"}
    return out


def write_outputs(res: CampaignResult, out_dir: str | os.PathLike, units: tuple[str, ...] | None = None,
                  plots: bool = True) -> dict[str, Any]:
    """Write runs.npz, summary.json, PNG plots and report.md into ``out_dir``; returns the summary.

    The batch parts the campaign streamed into ``out_dir/runs/`` are removed once runs.npz is on disk.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    save_runs(res, out / "runs.npz")
    if res.parts_dir is not None and Path(res.parts_dir).resolve() == (out / "runs").resolve():
        remove_parts(res.parts_dir)
        res.parts_dir = None
    summary = summarize(res, units)
    atomic_write(out / "summary.json", json.dumps(summary, indent=1).encode())
    figs = plot_campaign(res, out, units) if plots else []
    (out / "report.md").write_text(_markdown(summary, figs))
    return summary


def plot_campaign(res: CampaignResult, out: Path, units: tuple[str, ...] | None = None) -> list[str]:
    """Mean +- std and min/max of the longitudinal states with the kept traces, histograms of
    peaks, envelope exits."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    valid = res.valid
    names = res.state_names
    units = units or ("",) * len(names)
    files: list[str] = []
    shown = [n for n in LONGITUDINAL if n in names] or list(names[:6])
    fig, axes = plt.subplots(len(shown), 1, figsize=(8, 2.0 * len(shown)), sharex=True)
    axes = np.atleast_1d(axes)
    kept = np.flatnonzero(valid[res.trace_rows])[:PLOTTED_TRACES]
    for ax, name in zip(axes, shown):
        j = names.index(name)
        f, u = _deg(name, units[j])
        if valid.any():
            ts = time_series(res, name)
            if kept.size:
                ax.plot(res.t, res.trace_x[:, kept, j] * f, color="0.6", lw=0.5, alpha=0.5)
                ax.plot([], [], color="0.6", lw=0.5, label=f"{kept.size} kept runs")
            ax.fill_between(res.t, (ts["mean"] - ts["std"]) * f, (ts["mean"] + ts["std"]) * f, alpha=0.3,
                            label="mean +- std")
            ax.plot(res.t, ts["mean"] * f, label="mean")
            ax.plot(res.t, ts["min"] * f, "k--", lw=0.8, label="min / max")
            ax.plot(res.t, ts["max"] * f, "k--", lw=0.8)
        ax.set_ylabel(f"{name} [{u}]" if u else name)
        ax.grid(True, alpha=0.3)
    if valid.any():
        axes[0].legend(loc="best", fontsize=8)
    else:
        axes[0].text(0.5, 0.5, "no run stayed inside the training box", transform=axes[0].transAxes,
                     ha="center")
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"Monte Carlo: {int(valid.sum())} of {res.config.runs} runs inside the training box")
    fig.tight_layout()
    fig.savefig(out / "spread_longitudinal.png", dpi=110)
    plt.close(fig)
    files.append("spread_longitudinal.png")

    peak_names = [n for n in ("q", "eta1", "eta2") if n in names]
    if peak_names and valid.any():
        fig, axes = plt.subplots(1, len(peak_names), figsize=(4 * len(peak_names), 3.2))
        for ax, name in zip(np.atleast_1d(axes), peak_names):
            j = names.index(name)
            f, u = _deg(name, units[j])
            ax.hist(res.runs.peak_abs_dev[valid, j] * f, bins=40, label=f"{int(valid.sum())} valid runs")
            ax.set_xlabel(f"peak |{name} - {name}(0)| [{u or '-'}]")
            ax.set_ylabel("runs")
            ax.legend(fontsize=8)
            ax.set_title(f"peak {name}")
        fig.tight_layout()
        fig.savefig(out / "peaks.png", dpi=110)
        plt.close(fig)
        files.append("peaks.png")

    exits = _exit_counts(res)
    fig, ax = plt.subplots(figsize=(7, 3))
    if exits:
        ax.bar(list(exits), list(exits.values()), label="runs whose first exit includes the variable")
        ax.legend(fontsize=8)
    else:
        ax.bar(["none"], [0], label="no run left the training box")
        ax.legend(fontsize=8)
    ax.set_ylabel("runs")
    ax.set_xlabel("variable")
    ax.set_title(f"training-box exits: {int((res.runs.done & res.runs.left_box).sum())} of {res.config.runs} runs")
    fig.tight_layout()
    fig.savefig(out / "envelope_exits.png", dpi=110)
    plt.close(fig)
    files.append("envelope_exits.png")

    if res.samples and valid.sum() >= 3:
        sens = sensitivity(res)
        cols = [j for j, y in enumerate(sens.outcomes) if y.startswith("peak ")]
        fig, ax = plt.subplots(figsize=(max(6.0, 0.45 * len(cols) + 2), 0.45 * len(sens.quantities) + 1.8))
        im = ax.imshow(sens.rho[:, cols], vmin=-1, vmax=1, cmap="RdBu_r", aspect="auto")
        ax.set_xticks(range(len(cols)), [sens.outcomes[j].split(" ", 1)[1] for j in cols], rotation=60)
        ax.set_yticks(range(len(sens.quantities)), list(sens.quantities))
        ax.set_xlabel("peak deviation of the state over the run")
        ax.set_title(f"Spearman rank correlation, {sens.runs} valid runs")
        fig.colorbar(im, ax=ax, label="rho")
        fig.tight_layout()
        fig.savefig(out / "sensitivity.png", dpi=110)
        plt.close(fig)
        files.append("sensitivity.png")
    return files


def _markdown(s: dict[str, Any], figs: list[str]) -> str:
    lines = [f"# Monte Carlo campaign: {s['runs']} runs",
             ""]
    if s["completed_runs"] < s["runs"]:
        lines.append(f"- **stopped early**: {s['completed_runs']} of {s['runs']} runs flown")
    lines += [f"- valid (inside the training box, finite): **{s['valid_runs']}**; left the box: "
              f"**{s['left_box_runs']}** (excluded from statistics); diverged: {s['diverged_runs']}",
              f"- wall time {s['wall_s']:.2f} s, {s['runs_per_s']:.1f} runs/s at {s['step_rate_hz']:g} Hz RK4 "
              f"({s['batches']} batches of {s['batch_size']}, {s['executor']})",
              f"- sampling {s['sampling']}, seed {s['seed']}",
              "",
              "| state | unit | final mean | final std | final p5 | final p95 | peak deviation p95 |",
              "|---|---|---|---|---|---|---|"]
    for name, f in s["final_state"].items():
        pk = s["peak_abs_deviation_from_initial"][name]
        lines.append(f"| {name} | {f['unit']} | {f['mean']:.6g} | {f['std']:.4g} | {f['p5']:.6g} | "
                     f"{f['p95']:.6g} | {pk['p95']:.4g} |")
    if s["exit_counts_by_variable"]:
        lines += ["", "Envelope exits by variable: " +
                  ", ".join(f"{k}: {v}" for k, v in s["exit_counts_by_variable"].items())]
    if "sensitivity" in s and s["sensitivity"]["drivers"]:
        lines += ["", f"## What drives the outcome ({s['sensitivity']['method']}, "
                      f"{s['sensitivity']['runs']} runs)", "",
                  "| outcome | driver | rho |", "|---|---|---|"]
        for y, d in s["sensitivity"]["drivers"].items():
            if y.startswith("peak "):
                lines.append(f"| {y} | {d['quantity']} | {d['rho']:+.3f} |")
    if "reference_check" in s:
        rc = s["reference_check"]
        lines += ["", f"## Reference-plant check ({len(rc['runs'])} runs)", "",
                  "| state | max normalized error (eq. 16) | mean normalized error |", "|---|---|---|"]
        for name in rc["max_norm_error"]:
            lines.append(f"| {name} | {rc['max_norm_error'][name]:.3e} | {rc['mean_norm_error'][name]:.3e} |")
    lines += [""] + [f"![{f}]({f})" for f in figs] + [""]
    return "\n".join(lines)
