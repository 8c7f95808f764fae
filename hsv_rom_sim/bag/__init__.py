"""rosbag2-style MCAP bags: writer, reader, schemas (ros2msg text) and recovery of truncated files,
through the ``mcap`` and ``mcap_ros2`` libraries (public API only; ``_mcap`` holds what they lack).

Importing this package does not import rclpy; the writer/reader import it only to (de)serialise
message objects. The names below load on first use (PEP 562): a node that only serialises
(``bag.cdr``) and records nothing does not import mcap (~60 ms of every sim_node start).
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .reader import BagMessage, BagReader, BagReadError, TopicInfo
    from .writer import BagWriteError, BagWriter

__all__ = ["BagWriter", "BagWriteError", "BagReader", "BagReadError", "BagMessage", "TopicInfo"]

_WHERE = {"BagWriter": "writer", "BagWriteError": "writer", "BagReader": "reader",
          "BagReadError": "reader", "BagMessage": "reader", "TopicInfo": "reader"}


def __getattr__(name: str) -> Any:
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{where}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
