"""``analyze report``: one markdown page with the bag summary, the comparison table and the plots."""
from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from .info import BagInfo

__all__ = ["write_report"]


def _md_table(header: list[str], rows: list[list[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def write_report(out_dir: str | Path, infos: list[BagInfo | None], runs: list[Any],
                 figures: dict[str, str], comparison: Any = None) -> Path:
    """Write ``report.md`` (and ``summary.json``) into ``out_dir``; figures are linked relatively."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# Run report: {', '.join(Path(r.path).name for r in runs)}", "",
             f"Generated {time.strftime('%Y-%m-%d %H:%M:%S')} by `analyze report`.", ""]
    summary: dict[str, Any] = {"runs": []}
    for i, (info, run) in enumerate(zip(infos, runs)):
        tag = "AB"[i] if len(runs) > 1 else ""
        lines.append(f"## {tag + ': ' if tag else ''}`{run.path}`")
        lines.append("")
        if info is not None:
            lines.append(f"{info.message_count} messages over {info.duration_s:.3f} s"
                         + (" — **unfinished bag** (read by scanning; `analyze recover` repairs it)"
                            if info.truncated else "") + ".")
            lines.append("")
            rows = [[f"`{t.name}`", t.msg_type, t.count, f"{t.rate_hz:.2f}" if t.rate_hz else "-",
                     f"{t.max_interval_s:.4f}" if t.max_interval_s is not None else "-", len(t.gaps), t.qos]
                    for t in info.topics]
            lines.append(_md_table(["topic", "type", "count", "rate [Hz]", "max interval [s]", "gaps", "QoS"], rows))
            lines.append("")
            for s in info.issues:
                lines.append(f"- issue: {s}")
        roles = {r: s.topic for r, s in getattr(run, "streams", {}).items()}
        if roles:
            lines.append("")
            lines.append("Topics used: " + ", ".join(f"{r} = `{t}`" for r, t in roles.items())
                         + f"; {run.t_ns.size} aligned rows.")
        lines.append("")
        summary["runs"].append({"path": run.path, "rows": int(run.t_ns.size), "roles": roles,
                                "info": info.to_dict() if info is not None else None})
    if comparison is not None:
        lines += ["## Comparison (eq. 16)", "",
                  "Normalized error |x_A - x_B| / max|x_A| per state (A is the reference); "
                  f"overlap {comparison.overlap_s[0]:.3f} .. {comparison.overlap_s[1]:.3f} s, "
                  f"{comparison.t.size} samples, align = {comparison.align}.", ""]
        judged = comparison.widths_from is not None
        rows = [[s.name, s.unit, f"{100 * s.max:.4g}", f"{100 * s.mean:.4g}", f"{s.t_max_s:.4f}",
                 f"{s.max_abs:.4g}"] + ([f"{100 * s.range_norm:.4g}" if s.range_norm is not None else "-",
                                         "static" if s.moving is False else "yes"] if judged else [])
                for s in comparison.states]
        lines.append(_md_table(["state", "unit", "max error [%]", "mean error [%]", "t of max [s]",
                                "max abs error [unit]"] + (["max error / width [%]", "judged"] if judged else []),
                               rows))
        lines.append("")
        if judged:
            sm = comparison.summary()
            lines.append(f"Judged: eq. 16 of the states whose reference moves by more than {comparison.moving_k:g} "
                         f"x their envelope width (widths {comparison.widths_from}); worst "
                         f"{sm['worst_state']} {100 * (sm['worst_max'] or 0.0):.4g} %.")
            lines.append("")
        for n in comparison.notes:
            lines.append(f"- {n}")
        lines.append("")
        summary["comparison"] = comparison.summary()
    titles = {"rigid_states": "Rigid-body states", "modal_states": "Modal states",
              "fins": "Fin commands and positions", "errors": "Normalized errors",
              "step_timing": "Step timing"}
    for key, path in figures.items():
        rel = Path(path).relative_to(out) if Path(path).is_relative_to(out) else Path(path)
        lines += [f"## {titles.get(key, key)}", "", f"![{titles.get(key, key)}]({rel.as_posix()})", ""]
    md = out / "report.md"
    md.write_text("\n".join(lines), encoding="utf-8")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str), encoding="utf-8")
    return md
