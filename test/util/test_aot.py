"""The stepping process's kernels built ahead of time (util/aot.py, sim/aot_build.py): the same
bits as numba's JIT, no numba loaded, keyed by the kernels and the CPU, and a missing or broken
build falls back to the JIT."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hsv_rom_sim.util import aot
from hsv_rom_sim.util.jit import jit_available

pytestmark = pytest.mark.skipif(not jit_available(), reason="numba not installed (the 'fast' extra)")

#: flies 2,000 steps (1-deg sines on the four fins, the envelope guard on; Dryden turbulence of
#: argv[4] or none) in a new process with the dynamics loaded compiled=argv[2]; prints whether numba
#: was loaded and the kernels' class
FLY = """
import json, sys
import numpy as np
from hsv_rom_sim.sim.dynamics import load_dynamics
from hsv_rom_sim.sim.envelope import make_envelope
from hsv_rom_sim.sim.integrators import FixedStepSim
from hsv_rom_sim.sim.air import AirSource, air_spec_from_config, reference_of
model, compiled, out, turb = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3], sys.argv[4]
d = load_dynamics({"kind": "rom", "model_path": model, "compiled": compiled})
x0, u0 = d.trim
air = None if turb == "none" else AirSource(air_spec_from_config(turb, seed=7), reference_of(d), 1e-3,
                                            kernels=d.kernels)
sim = FixedStepSim(d, 1e-3, x0, u0, envelope=make_envelope(d, d.state_names, d.input_names, "warn", [], 0.0),
                   air=air)
X = []
for k in range(2000):
    sim.step(u0 + np.deg2rad(1.0) * np.sin(k * 1e-3 * np.array([3.0, 5.0, 7.0, 11.0])))
    X.append(np.concatenate([sim.x, sim.state_rate(), [sim.n_outside]]))
np.save(out, np.array(X))
print(json.dumps({"numba": "numba" in sys.modules, "kernels": type(d.kernels).__name__}))
"""


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """This host's build (``make setup`` made it), or one built here (about 20-30 s)."""
    p = aot.aot_path()
    if p.is_file():
        return p
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler: numba.pycc cannot build (the stepper starts on numba's JIT)")
    from hsv_rom_sim.sim.aot_build import build_aot
    return build_aot(quiet=True)


def _fly(model: str, compiled: object, out: Path, turbulence: str = "none") -> tuple[dict, np.ndarray]:
    p = subprocess.run([sys.executable, "-c", FLY, model, json.dumps(compiled), str(out), turbulence], check=True,
                       capture_output=True, text=True, timeout=300)
    return json.loads(p.stdout.strip().splitlines()[-1]), np.load(out)


@pytest.mark.parametrize("model, turbulence", [("envelope", "none"), ("paper", "none"), ("envelope", "severe")])
def test_the_built_step_and_rate_equal_the_jit_bit_for_bit_without_loading_numba(model, turbulence, built,
                                                                                tmp_path):
    """Both shipped models' records through the build (compiled: "aot") and through numba's JIT
    (compiled: None), each in a process of its own, and the envelope model in severe turbulence
    (the Dryden block through the build too): every state, state rate and envelope count of
    2,000 steps equal in every bit; the build's process never imports numba."""
    info, X = _fly(model, "aot", tmp_path / "aot.npy", turbulence)
    assert info == {"numba": False, "kernels": "AotKernels"}
    info_jit, Xj = _fly(model, None, tmp_path / "jit.npy", turbulence)
    assert info_jit == {"numba": True, "kernels": "NoneType"}
    assert X.shape == Xj.shape == (2000, 2 * 16 + 1)
    np.testing.assert_array_equal(X, Xj)
    assert np.ptp(X[:, 10]) > 1e-4                  # theta moved: the fins did something


def test_the_build_is_keyed_by_the_kernel_sources_and_the_cpu(monkeypatch, tmp_path):
    """Another kernel source (or another CPU) is another directory: a stale or foreign build is
    never loaded."""
    base = aot.aot_dir()
    assert base.name.endswith("-" + aot._cpu_key()) and "numba" in base.name
    src = tmp_path / "kernels.py"
    src.write_text("# a changed kernel\n")
    import hsv_rom_sim.util.jit as jit
    monkeypatch.setattr(jit, "kernel_sources", lambda: [src])
    aot.aot_dir.cache_clear()
    try:
        assert aot.aot_dir() != base and aot.aot_dir().parent == base.parent
    finally:
        aot.aot_dir.cache_clear()


def test_a_missing_or_broken_build_is_none_and_the_model_steps_on_the_jit(tmp_path):
    """No file, or a file that is no extension module: load_aot gives None, and a model loaded
    with compiled="aot" where there is no build is numba's compiled model."""
    assert aot.load_aot(tmp_path / "none.so") is None
    bad = tmp_path / "bad.so"
    bad.write_bytes(b"not an ELF file")
    assert aot.load_aot(bad) is None
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "empty"), "PATH": "/usr/bin:/bin"}
    code = ("from hsv_rom_sim.sim.dynamics import load_dynamics; import sys; "
            "d = load_dynamics({'kind': 'rom', 'model_path': 'paper', 'compiled': 'aot'}); "
            "print(d.compiled is not None, d.kernels is None, 'numba' in sys.modules)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                       env={**env, "PYTHONPATH": str(Path(__file__).resolve().parents[2])})
    assert p.returncode == 0, p.stderr[-2000:]
    assert p.stdout.split() == ["True", "True", "True"]


def test_the_stepper_says_once_that_it_starts_on_the_jit_without_a_build(tmp_path):
    """The stepping process, with no build for its cache directory, loads numba's kernels and
    says so in one line naming the command that builds them."""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "empty"), "PATH": "/usr/bin:/bin",
           "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    p = subprocess.run([sys.executable, "-m", "hsv_rom_sim.realtime", "--stdin"], input="", capture_output=True,
                       text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-2000:]
    lines = [ln for ln in p.stderr.splitlines() if "ahead-of-time" in ln]
    assert len(lines) == 1 and "python -m hsv_rom_sim.sim.aot_build" in lines[0], p.stderr


def test_the_stepper_builds_sim_node_s_default_model_early_and_only_takes_it_for_that_model():
    """While the node sets itself up, a stepper on the build loads the shipped default model
    (realtime/process.py): it is taken when the node's configuration names that model (its spec
    from sim.config.dynamics_spec with no parameter given, or the default model's file by path),
    and not for another model, another plant or any other key."""
    from hsv_rom_sim.realtime.process import DEFAULT_DYNAMICS, _same_dynamics
    from hsv_rom_sim.rom.model_file import default_model_path
    from hsv_rom_sim.sim.config import dynamics_spec, validate_config

    def sent(raw):                               # what the stepper compares: the node's spec on the build
        return {**dynamics_spec(validate_config(raw)), "compiled": "aot"}
    assert _same_dynamics(sent({}), DEFAULT_DYNAMICS)
    assert _same_dynamics(sent({"model_path": str(default_model_path())}), DEFAULT_DYNAMICS)
    assert not _same_dynamics(sent({"model_path": "paper"}), DEFAULT_DYNAMICS)
    assert not _same_dynamics(sent({"plant": "reference"}), DEFAULT_DYNAMICS)
    assert not _same_dynamics({**sent({}), "envelope_box": {}}, DEFAULT_DYNAMICS)
    assert not _same_dynamics({**sent({}), "compiled": False}, DEFAULT_DYNAMICS)
