"""Shared output of the benchmark scripts: a figure table on stdout and the JSON file."""
from __future__ import annotations

import json
from typing import Any


def print_figures(out: dict[str, Any], width: int = 32) -> None:
    """One row per scalar figure (dicts and lists go only to the JSON)."""
    print(f"{'figure':{width}s} {'value':>14s}")
    for k, v in out.items():
        if isinstance(v, (dict, list)):
            continue
        print(f"{k:{width}s} {v:>14.6g}" if isinstance(v, float) else f"{k:{width}s} {v!s:>14s}")


def write_json(out: dict[str, Any], path: str | None) -> None:
    if path:
        with open(path, "w") as fh:
            json.dump(out, fh, indent=1)
