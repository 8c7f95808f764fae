"""Plants used by tests that run in subprocesses (importable as plants_for_tests:Class)."""
import time

import numpy as np

from hsv_rom_sim.plants.chain import SpringMassChain
from hsv_rom_sim.plants.ic3x.plant import IC3XPlant


class SlowChain(SpringMassChain):
    """The chain, sleeping ``delay_s`` per evaluation call (to kill a run part-way)."""

    plant_id = "slow_chain"

    def __init__(self, delay_s: float = 0.2, **kw):
        super().__init__(**kw)
        self.delay_s = float(delay_s)

    def config(self):
        return {**super().config(), "delay_s": self.delay_s}

    def f(self, X, U):
        time.sleep(self.delay_s)
        return super().f(X, U)


class WrongShapeAfter(SpringMassChain):
    """Returns a wrong-shape result once its first state exceeds ``threshold`` (a broken plant)."""

    plant_id = "wrong_shape"

    def __init__(self, threshold: float = 0.5, **kw):
        super().__init__(**kw)
        self.threshold = threshold

    def f(self, X, U):
        out = super().f(X, U)
        if np.any(X[:, 0].real > self.threshold):
            return out[:, :-1]
        return out


class NaNInCorner(SpringMassChain):
    """Returns NaN rates where x1 > 1.4 and raises where x1 < -1.45 (bad points, not a bad plant)."""

    plant_id = "nan_corner"

    def f(self, X, U):
        if np.any(X[:, 0].real < -1.45):
            raise FloatingPointError("solver diverged")
        out = super().f(X, U)
        return np.where((X[:, :1].real > 1.4), np.nan, out)


def random_vehicles(n: int, seed: int, n_loads: int = 8):
    """n dispersed vehicles (a run axis on every field of plants.flow.VehicleDispersion): mass,
    inertia and coefficient factors 1 +- 5 %, CG offsets of 2 cm, coefficient biases of 1e-4."""
    from hsv_rom_sim.plants.flow import VehicleDispersion
    rng = np.random.default_rng(seed)
    return VehicleDispersion(mass_scale=1 + 0.05 * rng.standard_normal(n),
                             inertia_scale=1 + 0.05 * rng.standard_normal((n, 3)),
                             cg_offset_m=0.02 * rng.standard_normal((n, 3)),
                             coeff_scale=1 + 0.05 * rng.standard_normal((n, n_loads)),
                             coeff_bias=1e-4 * rng.standard_normal((n, n_loads)))


class FinLimitedIC3X(IC3XPlant):
    """The IC3X plant, raising once any fin passes ``fail_above_rad`` (trim 0.26 rad; a plant that breaks mid-run)."""

    fail_above_rad = 0.3

    def f(self, X, U):
        if np.any(np.abs(np.real(U)) > self.fail_above_rad):
            raise RuntimeError(f"injected plant failure: a fin passed {self.fail_above_rad} rad")
        return super().f(X, U)
