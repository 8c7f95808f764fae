"""The stepping process's kernels compiled ahead of time: its first step without loading numba.

numba's JIT costs the stepping process ~1.5 s of a 2-core host before its first step even with
every kernel in its disk cache (importing numba, its numpy typing, its registries:
docs/architecture.md, "Start-up"). ``numba.pycc`` compiles the same Python functions into an
extension module ahead of time; importing that takes about a millisecond and loads no numba
(benchmarks/aot_probe.py). sim/aot_build.py builds such a module; this module finds and loads it:

- **Entries**, per record type (rom/records.py's PolyRate, the paper form; rom/envelope/records.py's
  EnvRate, the envelope form), named by the record's field count n (as compiled code tells record
  types apart): ``step_r<n>(rt, pt, x, fins, cmd, xn, new, fr, st) -> (code, outside count)``,
  sim/kernels.py's fixed step, and ``rate_r<n>(rt, x, u) -> x_dot``, rom/kernels.py's single-point
  rate; and ``dryden``, sim/kernels.py's Dryden block (a turbulent run's gusts). :class:`AotKernels`
  calls them as sim/kernels.step, rom/kernels.rate_point and sim/kernels.dryden_block are called
  (FixedStepSim, the models and the turbulence do, when the dynamics were loaded with
  ``compiled: "aot"``).
- **Same bits**: the same functions, the same LLVM and the same CPU (``target_cpu = "host"``, as
  numba's JIT compiles), so a step equals the JIT's bit for bit (a test; benchmarks/aot_probe.py),
  and the lockstep tests compare the stepper's runs with offline ones on the JIT.
- **Where**: ``<cache>/hsv_rom_sim/aot/<package>-numba<version>-numpy<version>-<kernel hash>-<cpu>/``
  (util/jit.py's cache root and kernel sources, numpy's version, whose C interface the module is
  built against, and this host's CPU model and flags: a home directory shared by
  several machines never loads another CPU's build). It is the package's own build output in its
  own cache, keyed by the kernels' sources, as numba's cache is; a model file never brings code.
- **Who builds**: ``python -m hsv_rom_sim.sim.aot_build`` (``make setup`` runs it, once per
  installation, package version and CPU; it needs a C compiler). Without a build the stepper
  starts on numba's JIT and says so in one line.
"""
from __future__ import annotations

import functools
import hashlib
import importlib.machinery
import importlib.util
import platform
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

__all__ = ["AotKernels", "aot_dir", "aot_path", "compiled_choice", "load_aot", "MODULE_NAME"]

#: the built extension module's name
MODULE_NAME = "hsv_rom_sim_aot"


def _cpu_key() -> str:
    """This host's machine, CPU model and flags (Linux /proc/cpuinfo; else the platform's words)."""
    words = [platform.machine(), platform.processor()]
    try:
        with open("/proc/cpuinfo") as fh:
            seen: set[str] = set()
            for line in fh:
                key = line.split(":", 1)[0].strip()
                if key in ("model name", "flags", "Features", "CPU implementer", "CPU part") and key not in seen:
                    seen.add(key)
                    words.append(line.strip())
    except OSError:
        pass
    return hashlib.sha256("\n".join(words).encode()).hexdigest()[:12]


@functools.lru_cache(maxsize=1)
def aot_dir() -> Path:
    """``<cache>/hsv_rom_sim/aot/<package>-numba<version>-numpy<version>-<kernel hash>-<cpu>`` (no
    numba import)."""
    from importlib.metadata import PackageNotFoundError, version

    from .jit import cache_root, kernel_hash
    from .version import package_version
    try:
        nb = version("numba")
    except PackageNotFoundError:
        nb = "none"
    # numpy's version too: the module is built against numpy's C interface
    return cache_root() / "aot" / f"{package_version()}-numba{nb}-numpy{np.__version__}-{kernel_hash()}-{_cpu_key()}"


def aot_path() -> Path:
    """The built module's file (it may not exist)."""
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    return aot_dir() / f"{MODULE_NAME}{suffix}"


class AotKernels:
    """The entries of a loaded build, called as sim/kernels.step and rom/kernels.rate_point."""

    def __init__(self, module: ModuleType) -> None:
        from ..rom.records import record_args   # (here, not at the top: rom imports this module)
        self._args = record_args
        self.module = module
        self.path = str(getattr(module, "__file__", ""))
        #: record field count (how the compiled entries tell record types apart) -> entry
        self._step: dict[int, Any] = {}
        self._rate: dict[int, Any] = {}
        self._rates: dict[int, Any] = {}
        table = {"step": self._step, "rate": self._rate, "rates": self._rates}
        for name in dir(module):
            kind, _, n = name.partition("_r")
            if kind in table and n.isdigit():
                table[kind][int(n)] = getattr(module, name)

    def supports(self, rec: Any) -> bool:
        """Whether the build has entries for ``rec``'s record type."""
        return len(rec) in self._step

    def supports_batch(self, rec: Any) -> bool:
        """Whether the build has a batch of rates for ``rec``'s record type (the envelope form)."""
        return len(rec) in self._rates

    def step(self, rec: Any, p: tuple, x: np.ndarray, fins: np.ndarray, cmd: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, np.ndarray, int]:
        """sim/kernels.step: (x', fins', fin_rate, code, envelope status (d,) int8, outside count)."""
        rt = self._args(rec)
        c = np.ascontiguousarray           # the entries take C-contiguous float64 (no copy when so)
        x, fins, cmd = c(x, dtype=float), c(fins, dtype=float), c(cmd, dtype=float)
        xn, new, fr = np.empty(x.shape[0]), np.empty(fins.shape[0]), np.empty(fins.shape[0])
        st = np.empty(p[8].shape[0], dtype=np.int8)          # p[8]: eidx (sim/records.StepParams)
        code, nout = self._step[len(rt)](rt, p, x, fins, cmd, xn, new, fr, st)
        return xn, new, fr, code, st, nout

    def dryden_block(self, Phi: np.ndarray, G: np.ndarray, C: np.ndarray, x0: np.ndarray, w: np.ndarray,
                     y: np.ndarray, xn: np.ndarray) -> None:
        """sim/kernels.dryden_block: the Dryden filters' recursion (sim/turbulence.py)."""
        c = np.ascontiguousarray
        self.module.dryden(c(Phi, dtype=float), c(G, dtype=float), c(C, dtype=float), c(x0, dtype=float),
                           c(w, dtype=float), y, xn)

    def rate_point(self, rec: Any, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """rom/kernels.rate_point: x_dot (n,) at one point."""
        rt = self._args(rec)
        return self._rate[len(rt)](rt, np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(u, dtype=float))

    def rates_batch(self, rec: Any, X: np.ndarray, U: np.ndarray, A: np.ndarray, V: np.ndarray
                    ) -> np.ndarray:
        """rom/envelope/kernels.rates_batch on one thread, its arrays as rom/envelope/records.py's
        ``batch_args`` makes them: x_dot (N, n), each row the same bits as :meth:`rate_point`."""
        rt = self._args(rec)
        out = np.empty(X.shape)
        self._rates[len(rt)](rt, X, U, A, V, out)
        return out


def compiled_choice(want: bool | str | None) -> tuple[bool, AotKernels | None]:
    """A model's ``compiled`` setting -> (build the compiled record?, the build to step it or None):
    True / False as given, None when numba is there, "aot" through this host's build when there is
    one (numba is then not loaded), else as None."""
    aot = load_aot() if want == "aot" else None
    if aot is not None:
        return True, aot
    if want in (None, "aot"):
        from .jit import jit_available
        return jit_available(), None
    return bool(want), None


def load_aot(path: Path | None = None) -> AotKernels | None:
    """The build for this host and these kernels, or None (none built, or it does not load);
    loaded once per process."""
    return _load(str(aot_path() if path is None else path))


@functools.lru_cache(maxsize=4)
def _load(path: str) -> AotKernels | None:
    p = Path(path)
    if not p.is_file():
        return None
    try:
        loader = importlib.machinery.ExtensionFileLoader(MODULE_NAME, str(p))
        spec = importlib.util.spec_from_file_location(MODULE_NAME, str(p), loader=loader)
        if spec is None:
            return None
        mod = importlib.util.module_from_spec(spec)
        loader.exec_module(mod)
        return AotKernels(mod)
    except Exception:             # any failure to load (another numpy's interface...): numba's JIT serves
        return None
