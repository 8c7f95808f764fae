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


#: the envelope model's batch of rates (still air; a gust per row and a dispersed vehicle per row)
#: and autopilot_node's gains from its linearisation, loaded compiled=argv[1]
BATCH = """
import json, sys
import numpy as np
from hsv_rom_sim.control.autopilot import gains_for
from hsv_rom_sim.plants.flow import VehicleDispersion
from hsv_rom_sim.sim.dynamics import load_dynamics
d = load_dynamics({"kind": "rom", "model_path": "envelope", "compiled": json.loads(sys.argv[1])})
x0, u0 = (np.asarray(a) for a in d.trim)
rng = np.random.default_rng(3)
X = x0 + 1e-2 * rng.standard_normal((300, 16)) * (1.0 + np.abs(x0))
U = u0 + np.deg2rad(2.0) * rng.standard_normal((300, 4))
air = np.zeros((300, 9)); air[:, :3] = rng.standard_normal((300, 3))
veh = VehicleDispersion(mass_scale=1.0 + 0.02 * rng.standard_normal(300),
                        cg_offset_m=0.01 * rng.standard_normal((300, 3)))
g = gains_for(d).table()
np.savez(sys.argv[2], still=d.rates(X, U), gust=d.rates(X, U, air=air), vehicle=d.rates(X, U, vehicle=veh),
         gains=np.array(list(g.values())))
print(json.dumps({"numba": "numba" in sys.modules}))
"""


def test_the_built_batch_of_rates_and_the_autopilot_gains_equal_the_jit_bit_for_bit(built, tmp_path):
    """The envelope model's batch of rates through the build (what autopilot_node linearises on,
    so that it starts without numba) equals numba's parallel batch in every bit, in still air,
    with a gust per row and with a dispersed vehicle per row; so do the gains designed on it."""
    out = {}
    for mode in ("aot", None):
        f = tmp_path / f"{mode}.npz"
        p = subprocess.run([sys.executable, "-c", BATCH, json.dumps(mode), str(f)], check=True,
                           capture_output=True, text=True, timeout=300)
        out[mode] = (json.loads(p.stdout.strip().splitlines()[-1])["numba"], dict(np.load(f)))
    assert out["aot"][0] is False and out[None][0] is True
    a, j = out["aot"][1], out[None][1]
    assert a.keys() == j.keys() == {"still", "gust", "vehicle", "gains"}
    for k in a:
        np.testing.assert_array_equal(a[k], j[k], err_msg=k)
    assert a["still"].shape == (300, 16) and np.all(np.isfinite(a["still"]))
    assert np.abs(a["gust"] - a["still"]).max() > 0 and np.abs(a["vehicle"] - a["still"]).max() > 0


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
