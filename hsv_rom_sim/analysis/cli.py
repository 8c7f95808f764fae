"""The ``analyze`` command (console script and ``ros2 run hsv_rom_sim analyze``).

  analyze info BAG [--json PATH]                       topics, types, counts, rates, duration, gaps
  analyze export BAG [-o DIR] [--format csv,npz]       aligned states, modes, fins, commands
  analyze compare A B [--json PATH] [--align ...]      eq. 16 error of B against reference A
                                                       (B or A may be a .npz/.csv reference trace),
                                                       judged on the states that move [--model PATH]
  analyze plot BAG [BAG_B] [-o DIR]                    PNG figures, one per concern
  analyze report BAG [BAG_B] [-o DIR]                  markdown page: summary table + plots
  analyze recover BAG [-o DIR] [--json PATH]           salvage a truncated bag, say what was lost

Exit status: 0 ok, 1 bad input or unreadable bag, 2 usage, 3 compare above --fail-above.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Sequence

__all__ = ["main", "build_parser"]


def _topic_overrides(items: Sequence[str] | None) -> dict[str, str]:
    out = {}
    for it in items or []:
        if "=" not in it:
            raise ValueError(f"--topic {it!r}: expected ROLE=TOPIC, e.g. odom=/hsv/odom")
        role, topic = it.split("=", 1)
        out[role.strip()] = topic.strip()
    return out


def _default_out(bag: str, suffix: str) -> Path:
    p = Path(bag)
    base = p.with_suffix("") if p.is_file() else p
    return base.parent / f"{base.name}_{suffix}"


def cmd_info(a: argparse.Namespace) -> int:
    from .info import bag_info, format_info
    info = bag_info(a.bag, gap_factor=a.gap_factor)
    print(format_info(info))
    if a.json:
        Path(a.json).write_text(json.dumps(info.to_dict(), indent=2), encoding="utf-8")
    return 0


def cmd_export(a: argparse.Namespace) -> int:
    from .export import export_run
    from .extract import load_run
    formats = tuple(f.strip() for f in a.format.split(",") if f.strip())
    run = load_run(a.bag, overrides=_topic_overrides(a.topic))
    out = Path(a.output) if a.output else _default_out(a.bag, "export")
    man = export_run(run, out, formats)
    print(f"exported {man['rows']} aligned rows from {a.bag} to {out}: {', '.join(man['files'])}")
    for role, r in man["roles"].items():
        print(f"  {role:<14} {r['topic']:<28} {r['messages']:>7} msgs  {r['alignment']}")
    if run.truncated:
        print("warning: the bag is unfinished; exported what its complete chunks hold", file=sys.stderr)
    return 0


def _compare(a: argparse.Namespace):
    from .compare import compare_traces, trace_of_run
    from .extract import load_any
    ov = _topic_overrides(a.topic)
    ra = load_any(a.bag_a, overrides=ov)
    rb = load_any(a.bag_b, overrides=ov)
    states = [s.strip() for s in a.states.split(",")] if a.states else None
    cmp = compare_traces(trace_of_run(ra), trace_of_run(rb), states=states, align=a.align, **_judging(a))
    return ra, rb, cmp


def _judging(a: argparse.Namespace) -> dict:
    """compare_traces' widths (the states' envelope widths of ``--model``, default the shipped
    model: the suite's rule, judge the states that move), or none with ``--all-states``."""
    if a.all_states:
        return {}
    from ..sim.suite_metrics import model_envelope
    try:
        env = model_envelope(a.model)
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f"--model: {exc}") from None
    return {"widths": dict(zip(env.state_names, env.widths().tolist())), "moving_k": a.moving_k,
            "widths_from": f"of {a.model or 'the shipped default model'} ({env.source})"}


def cmd_compare(a: argparse.Namespace) -> int:
    _, _, cmp = _compare(a)
    print(cmp.table())
    if a.json:
        cmp.write_json(a.json)
    if a.fail_above is not None:
        worst = cmp.worst_max()
        if worst > a.fail_above:
            print(f"max normalized error {worst:.4g} > --fail-above {a.fail_above}", file=sys.stderr)
            return 3
    return 0


def cmd_plot(a: argparse.Namespace, report: bool = False) -> int:
    from .compare import compare_traces, trace_of_run
    from .extract import load_any
    from .plots import plot_all
    ov = _topic_overrides(a.topic)
    runs = [load_any(a.bag, overrides=ov)]
    if a.bag_b:
        runs.append(load_any(a.bag_b, overrides=ov))
    cmp = (compare_traces(trace_of_run(runs[0]), trace_of_run(runs[1]), align=a.align, **_judging(a))
           if len(runs) == 2 else None)
    out = Path(a.output) if a.output else _default_out(a.bag, "report" if report else "plots")
    figs = plot_all(runs, out, cmp)
    if report:
        from .info import bag_info
        from .report import write_report
        infos = [bag_info(r.path) if r.streams else None for r in runs]
        md = write_report(out, infos, runs, figs, cmp)
        print(f"report: {md}")
    else:
        for k, p in figs.items():
            print(f"{k:<14} {p}")
    return 0


def cmd_recover(a: argparse.Namespace) -> int:
    from ..bag.recover import recover_bag
    out = Path(a.output) if a.output else None
    rep = recover_bag(a.bag, out, compression=a.compression)
    print(rep.summary())
    if a.json:
        Path(a.json).write_text(json.dumps(rep.to_dict(), indent=2), encoding="utf-8")
    return 0


def _moving_k(text: str) -> float:
    try:
        k = float(text)
    except ValueError:
        k = math.nan
    if not (0.0 < k < 1.0):
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1), got {text!r}")
    return k


def _judging_args(s: argparse.ArgumentParser) -> None:
    s.add_argument("--model", metavar="PATH",
                   help="the model file whose flight envelope gives each state's width (default: the shipped "
                        "default model)")
    s.add_argument("--moving-k", type=_moving_k, default=1e-3, metavar="K",
                   help="a state is judged when its reference moves by more than K x its envelope width "
                        "(default 1e-3, as the manoeuvre suite; in (0, 1))")
    s.add_argument("--all-states", action="store_true",
                   help="judge every state's eq. 16, also those that do not move (no widths)")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="analyze", description="Inspect, export, compare, plot and repair "
                                "rosbag2-style MCAP bags of hsv_rom_sim runs.")
    sub = p.add_subparsers(dest="cmd", required=True)
    topic_help = "ROLE=TOPIC to pick a topic by hand (roles: odom, modal_states, fin_state, fin_cmd, " \
                 "fin_cmd_joint, imu, diagnostics, clock); repeatable"

    s = sub.add_parser("info", help="topics, types, counts, rates, duration, gaps")
    s.add_argument("bag")
    s.add_argument("--json", metavar="PATH", help="also write the statistics as JSON")
    s.add_argument("--gap-factor", type=float, default=3.0,
                   help="an interval longer than this x the median is a gap (default 3)")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("export", help="time-aligned states, modes, fins and commands to CSV and NPZ")
    s.add_argument("bag")
    s.add_argument("-o", "--output", metavar="DIR", help="output directory (default BAG_export)")
    s.add_argument("--format", default="csv,npz", help="csv, npz or csv,npz (default)")
    s.add_argument("--topic", action="append", metavar="ROLE=TOPIC", help=topic_help)
    s.set_defaults(func=cmd_export)

    for name, helptext in (("compare", "eq. 16 normalized error per state, B against reference A"),):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("bag_a", metavar="A", help="reference: bag, or .npz/.csv trace (offline simulation)")
        s.add_argument("bag_b", metavar="B", help="test: bag, or .npz/.csv trace")
        s.add_argument("--json", metavar="PATH", help="write the JSON summary here")
        s.add_argument("--align", choices=("start", "absolute"), default="start",
                       help="align the traces at their first samples (default) or use times as recorded")
        s.add_argument("--states", help="comma-separated state names (default: all 16 both have)")
        s.add_argument("--fail-above", type=float, metavar="E",
                       help="exit 3 when a judged state's max normalized error exceeds E (e.g. 0.05)")
        _judging_args(s)
        s.add_argument("--topic", action="append", metavar="ROLE=TOPIC", help=topic_help)
        s.set_defaults(func=cmd_compare)

    for name, helptext in (("plot", "PNG figures of states, modes, fins, errors, step timing"),
                           ("report", "one markdown page with the summary table and the plots")):
        s = sub.add_parser(name, help=helptext)
        s.add_argument("bag")
        s.add_argument("bag_b", nargs="?", metavar="BAG_B", help="a second run (or .npz/.csv reference) to overlay")
        s.add_argument("-o", "--output", metavar="DIR",
                       help=f"output directory (default BAG_{'plots' if name == 'plot' else 'report'})")
        s.add_argument("--align", choices=("start", "absolute"), default="start")
        _judging_args(s)
        s.add_argument("--topic", action="append", metavar="ROLE=TOPIC", help=topic_help)
        s.set_defaults(func=cmd_plot if name == "plot" else (lambda a: cmd_plot(a, report=True)))

    s = sub.add_parser("recover", help="salvage a truncated MCAP into a finished bag; report losses")
    s.add_argument("bag")
    s.add_argument("-o", "--output", metavar="DIR", help="new bag directory (default BAG_recovered)")
    s.add_argument("--compression", choices=("lz4", "zstd"), default=None, help="chunk compression of the output")
    s.add_argument("--json", metavar="PATH", help="write the recovery report as JSON")
    s.set_defaults(func=cmd_recover)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, KeyError, FileNotFoundError, FileExistsError, OSError) as exc:
        print(f"analyze {args.cmd}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"analyze {args.cmd}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
