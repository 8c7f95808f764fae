"""``train``: train an SVD ROM (Figure 1 loop) from a YAML config or flags and write the model.

    train --config config/train_ic3x.yaml                      (train_node: the same, with ROS progress)
    train --config config/train_chain.yaml --output /tmp/chain.npz
    train --plant mypkg.myplant:MyPlant --orders 2 3 --tolerance 1e-4 --output my.npz

Flags override the config's keys. Progress is drawn as a bar on a terminal (stderr). The training
itself never needs ROS; ``train_node`` (hsv_rom_sim/ros/train_node.py) runs this and publishes the
progress on ROS topics.

Exit status: 0 the tolerance was met and the model written (atomically); 3 the tolerance was not
met within the sample budget (best error printed; the model is written only with
``--save-unconverged``); 1 a bad config, plant or file (message names the field); 2 bad flags.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Protocol, Sequence

__all__ = ["main", "run", "build_parser", "config_from_args", "find_config", "ProgressSink",
           "EXIT_OK", "EXIT_ERROR", "EXIT_USAGE", "EXIT_UNCONVERGED"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_UNCONVERGED = 0, 1, 2, 3


class ProgressSink(Protocol):
    """Where progress events go besides the terminal bar (train_node: ROS topics)."""

    def publish(self, ev: Any, level: int = 0) -> None: ...

    def close(self) -> None: ...


class _NoSink:
    def publish(self, ev: Any, level: int = 0) -> None:
        pass

    def close(self) -> None:
        pass


def build_parser(prog: str = "train") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog=prog, description="Train an SVD reduced-order model (Klock & Cesnik 2017, "
        "Figure 1) and write the model file.")
    p.add_argument("--config", help="training YAML (see config/train_chain.yaml)")
    p.add_argument("--plant", help="plant: 'chain', 'ic3x' or 'package.module:Class'")
    p.add_argument("--plant-arg", action="append", default=[], metavar="KEY=VALUE",
                   help="plant constructor argument (YAML value), repeatable")
    p.add_argument("--plant-module", action="append", default=[], metavar="MODULE",
                   help="trust this module (or package) for a plant a config file names, "
                        "repeatable; a module given with --plant is trusted already")
    p.add_argument("--forms", nargs="+", choices=["1step", "2step_literal", "2step_exact", "envelope"])
    p.add_argument("--orders", nargs="+", type=int, help="polynomial orders to try (1..6)")
    p.add_argument("--basis", choices=["legendre", "monomial"])
    p.add_argument("--ranks", nargs="+", help="retained bases r to try ('full' = all)")
    p.add_argument("--tolerance", type=float, help="largest test NRMSE of any state rate")
    p.add_argument("--n-train", type=int, help="initial training samples m")
    p.add_argument("--n-test", type=int, help="testing samples k")
    p.add_argument("--budget", type=int, dest="sample_budget", help="most training samples")
    p.add_argument("--seed", type=int)
    p.add_argument("--compression-tol", type=float)
    p.add_argument("--workers", type=int, help="sampling processes (0 = all cores, 1 = serial)")
    p.add_argument("--store", help="directory for resumable sample chunks")
    p.add_argument("--output", "-o", help="model file to write (.npz)")
    p.add_argument("--save-unconverged", action="store_true", default=None,
                   help="write the best model even if the tolerance is not met")
    p.add_argument("--no-ros", action="store_true", help="(train_node) do not publish progress on ROS topics")
    p.add_argument("--quiet", "-q", action="store_true", help="no per-candidate log lines")
    return p


def _yaml_value(text: str) -> Any:
    from ..util.yamlio import load_yaml
    return load_yaml(text)


def config_from_args(args: argparse.Namespace):
    """A validated TrainConfig from ``--config`` plus flag overrides."""
    from .training import load_train_config
    over: dict[str, Any] = {}
    trusted = list(args.plant_module)
    if args.plant:
        over["plant"] = args.plant
        if ":" in args.plant:                      # named on the command line: the user's choice
            trusted.append(args.plant.split(":", 1)[0])
    if args.plant_arg:
        pa = {}
        for item in args.plant_arg:
            if "=" not in item:
                raise ValueError(f"--plant-arg: expected KEY=VALUE, got {item!r}")
            k, v = item.split("=", 1)
            pa[k.strip()] = _yaml_value(v)
        over["plant_args"] = pa
    for key in ("forms", "orders", "basis", "tolerance", "n_train", "n_test", "sample_budget",
                "seed", "compression_tol", "store", "output", "save_unconverged"):
        v = getattr(args, key, None)
        if v is not None:
            over[key] = list(v) if isinstance(v, list) else v
    if args.ranks:
        over["ranks"] = [None if r in ("full", "all") else int(r) for r in args.ranks]
    if args.workers is not None:
        over["executor"] = "serial" if args.workers == 1 else {"type": "local", "workers": args.workers}
    if args.config:
        cfg = load_train_config(find_config(args.config), over, plant_modules=trusted)
    else:
        if "plant" not in over:
            raise ValueError("give --config PATH or --plant SPEC")
        cfg = load_train_config({}, over, plant_modules=trusted)
    if over.get("n_train") and "sample_budget" not in over and cfg.sample_budget < cfg.n_train:
        cfg.sample_budget = cfg.n_train
    return cfg


def find_config(name: str) -> Path:
    """``name`` as given if it exists, else ``config/<name>`` of the source tree or of the
    installed package share (``ros2 run hsv_rom_sim train_node --config train_ic3x.yaml``)."""
    p = Path(name)
    if p.exists() or p.parent != Path("."):
        return p
    candidates = [Path(__file__).resolve().parents[2] / "config" / p.name,
                  Path(sys.prefix) / "share" / "hsv_rom_sim" / "config" / p.name]
    for c in candidates:
        if c.exists():
            return c
    return p


def run(args: argparse.Namespace, sink: ProgressSink | None = None, name: str = "train") -> int:
    """Train from parsed ``args``, write the model; the exit status. ``sink`` receives every
    progress event (``publish(event, level)``; ``close()`` at the end), e.g. train_node's ROS
    publisher."""
    err = sys.stderr

    def say(msg: str) -> None:
        print(f"[{name}] {msg}", file=err, flush=True)

    try:
        cfg = config_from_args(args)
    except ValueError as exc:
        say(f"error: {exc}")
        return EXIT_ERROR
    if not cfg.output:
        say("error: output: no model path (set 'output' in the config or pass --output)")
        return EXIT_ERROR
    from .model_file import save_model
    from .training import train
    from ..util.progress import ProgressBar
    ros: ProgressSink = sink if sink is not None else _NoSink()
    bar = ProgressBar("train", 1000, stream=err)
    state = {"last": ""}

    def on_progress(ev) -> None:
        bar.update(int(round(1000 * ev.fraction)), f"{ev.stage}: {ev.text}"[:70])
        if ev.stage != "sampling" or ev.text != state["last"]:
            ros.publish(ev)
        state["last"] = ev.text

    def log(line: str) -> None:
        if args.quiet and line.startswith("  "):
            return
        if bar.tty and bar.enabled:
            err.write("\r" + " " * 150 + "\r")
        say(line)

    t0 = time.perf_counter()
    try:
        say(f"training {cfg.plant} forms {list(cfg.forms)} orders {list(cfg.orders)}, tolerance "
            f"{cfg.tolerance:g}, {cfg.n_train}..{cfg.sample_budget} training + {cfg.n_test} testing samples")
        result = train(cfg, progress=on_progress, log=log)
    except (ValueError, RuntimeError, OSError) as exc:
        bar.close()
        say(f"error: {exc}")
        ros.close()
        return EXIT_ERROR
    except KeyboardInterrupt:
        bar.close()
        say("interrupted; nothing written")
        ros.close()
        return 130
    bar.close()
    m = result.model
    test = m.metrics["test"]
    say(f"best: {result.best.label()}, {m.metrics['n_train']} training samples, test NRMSE max "
        f"{test['nrmse_max']:.3e} ({test['worst_output']}), {m.metrics['coef_entries_compressed']} of "
        f"{m.metrics['coef_entries_dense']} coefficients kept, {time.perf_counter() - t0:.1f} s")
    if result.failed:
        say(f"{len(result.failed)} sample points failed and were left out (listed above)")
    out = Path(cfg.output)
    code = EXIT_OK
    if not result.converged:
        say(f"tolerance {cfg.tolerance:g} NOT reached within {cfg.sample_budget} training samples: "
            f"best test NRMSE {test['nrmse_max']:.3e}")
        code = EXIT_UNCONVERGED
        if not cfg.save_unconverged:
            say(f"model not written to {out} (use --save-unconverged to write it anyway)")
            ros.publish(_Final("failed", result), level=2)
            ros.close()
            return code
    try:
        save_model(m, out)
    except OSError as exc:
        say(f"error: cannot write {out}: {exc}")
        ros.close()
        return EXIT_ERROR
    say(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")
    ros.publish(_Final("done" if code == 0 else "unconverged", result), level=0 if code == 0 else 1)
    ros.close()
    return code


class _Final:
    def __init__(self, stage: str, result: Any) -> None:
        self.stage = stage
        self.fraction = 1.0
        self.n_train = result.model.metrics["n_train"]
        self.best_nrmse = result.model.metrics["test"]["nrmse_max"]
        self.text = result.model.summary()


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as exc:
        return EXIT_USAGE if exc.code else EXIT_OK
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
