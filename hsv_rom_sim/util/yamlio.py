"""YAML configuration files: read a mapping, refuse unknown keys with the allowed ones named.

Scalars follow PyYAML's safe loader (YAML 1.1) but for one thing: a number written with an
exponent and no decimal point (``1e-3``, ``3E+4``), a float in YAML 1.2 and in every
programming language, reads as a float here too, not as the string YAML 1.1 makes of it.
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Iterable, Mapping

import yaml

__all__ = ["read_yaml", "read_config", "load_yaml", "ConfigLoader"]


class ConfigLoader(yaml.SafeLoader):
    """yaml.SafeLoader that also reads ``1e-3``-style numbers as floats (module docstring)."""


ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float", re.compile(r"^[-+]?[0-9][0-9_]*[eE][-+]?[0-9]+$"), list("-+0123456789"))


def load_yaml(text: str) -> Any:
    """The document in ``text``, as :class:`ConfigLoader` reads it."""
    return yaml.load(text, Loader=ConfigLoader)  # noqa: S506 - a SafeLoader subclass


def read_yaml(path: str | Path) -> dict[str, Any]:
    """The top-level mapping of a YAML file ({} for an empty file); errors name the file."""
    p = Path(path)
    try:
        data = load_yaml(p.read_text())
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except yaml.YAMLError as exc:
        raise ValueError(f"{p}: not valid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{p}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def read_config(source: str | Path | Mapping[str, Any], allowed: Iterable[str],
                overrides: Mapping[str, Any] | None = None) -> tuple[dict[str, Any], Path | None]:
    """(mapping, directory of the file or None) from a YAML path or a mapping, with ``overrides``
    (None values skipped) applied; a key outside ``allowed`` raises ValueError naming it."""
    base_dir = None
    if isinstance(source, (str, Path)):
        base_dir = Path(source).resolve().parent
        cfg = read_yaml(source)
    else:
        cfg = dict(source)
    cfg.update({k: v for k, v in (overrides or {}).items() if v is not None})
    allowed = set(allowed)
    unknown = set(cfg) - allowed
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)} (allowed: {sorted(allowed)})")
    return cfg, base_dir
