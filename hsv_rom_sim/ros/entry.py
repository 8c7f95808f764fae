"""Console entry points (setup.py): start the stepper before the heavy imports, stop quietly.

``ros2 run hsv_rom_sim sim_node`` runs :func:`sim_node`: it makes SIGINT and SIGTERM exit with
code 0 even while the modules are still importing (the signal is noted, and sim_node's main stops
at its next safe point), spawns the stepping process at once (its
imports - numpy, numba, the compiled step - overlap the node's rclpy imports), initialises rclpy
and makes the process's DDS participant (:func:`early_participant`), then imports
:mod:`hsv_rom_sim.ros.sim_node` and runs its ``main``. Imports only the standard library itself
(rclpy in :func:`early_participant`).
"""
from __future__ import annotations

import signal
from typing import Any

__all__ = ["sim_node", "quiet_signals", "early_stepper", "early_participant", "stop_requested", "init_rclpy"]

#: the signal that asked the node to stop while it was still importing (0: none)
_STOPPED_BY = [0]


def _quiet(signum: int, frame: Any) -> None:
    # only noted, never raised: an exception raised here can land inside importlib (a weakref
    # callback of a module lock), which prints it as "Exception ignored ... Traceback" and
    # swallows it; the node checks the flag at its safe points instead
    _STOPPED_BY[0] = signum


def stop_requested() -> bool:
    """True once SIGINT or SIGTERM arrived (during the imports or sim_node's set-up). sim_node
    checks it between the steps of its set-up and while spinning, so a stop is never swallowed
    (an exception raised from a handler can be: by importlib's callbacks, a broad ``except`` or
    C++ code under a pybind11 module) and never prints a traceback."""
    return bool(_STOPPED_BY[0])


def quiet_signals() -> None:
    """SIGINT/SIGTERM only note a stop (:func:`stop_requested`), installed before the imports and
    again by sim_node's main; the node exits with code 0 at its next safe point, no traceback.
    rclpy is initialised without its own handlers (``SignalHandlerOptions.NO``): they would shut
    the context down under whatever runs at that moment (a half-built executor then prints a
    traceback from its ``__del__``); the node shuts it down itself once it has stopped."""
    signal.signal(signal.SIGINT, _quiet)
    signal.signal(signal.SIGTERM, _quiet)


def init_rclpy(args: list[str]) -> None:
    """``rclpy.init`` without rclpy's own signal handlers (see :func:`quiet_signals`)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)


def early_stepper() -> Any:
    """A stepping process standing by for its configuration (realtime/spawn.py)."""
    from ..realtime.spawn import spawn_stepper
    return spawn_stepper()


def early_participant(args: list[str]) -> Any:
    """rclpy's context and this process's DDS participant, made before sim_node's own imports
    (numpy, the model, the package: 0.1-0.4 s on a busy 2-core host), so that other processes
    discover it that much sooner. The participant comes with the context's first node: a hidden
    one (leading underscore, no parameter services, no rosout, none of the command line's
    remappings), destroyed once sim_node exists. None if rclpy fails here: main then reports."""
    import os
    import rclpy
    try:
        init_rclpy(args)
        return rclpy.create_node(f"_sim_node_boot_{os.getpid()}", use_global_arguments=False,
                                 start_parameter_services=False, enable_rosout=False)
    except Exception:   # noqa: BLE001 - main's own rclpy.init says what is wrong
        rclpy.try_shutdown()
        return None


def sim_node() -> int:
    import sys
    quiet_signals()
    stepper = early_stepper()
    boot = early_participant(sys.argv)
    from .sim_node import main
    return main(stepper=stepper, boot=boot)
