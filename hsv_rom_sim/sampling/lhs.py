"""Latin-hypercube sampling of a state/input box (paper section II.D, ref. 16).

Each of the n points falls in a distinct one of n equal strata along every dimension
(scipy.stats.qmc.LatinHypercube, scrambled); the same seed gives the same points.
"""
from __future__ import annotations

import numpy as np
from scipy.stats import qmc

from ..plants.base import SampleBox

__all__ = ["latin_hypercube", "unit_latin_hypercube", "batch_seed"]


def _check_n_seed(n: int, seed: int) -> None:
    if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
        raise ValueError(f"samples: must be an integer >= 1, got {n!r}")
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed: must be an integer >= 0, got {seed!r}")


def unit_latin_hypercube(d: int, n: int, seed: int) -> np.ndarray:
    """n points (n, d) in [0, 1)^d, one per stratum [k/n, (k+1)/n) in every dimension."""
    _check_n_seed(n, seed)
    if d < 1:
        raise ValueError(f"dimension: must be >= 1, got {d}")
    return qmc.LatinHypercube(d, scramble=True, rng=np.random.default_rng(int(seed))).random(int(n))


def latin_hypercube(box: SampleBox, n: int, seed: int) -> np.ndarray:
    """n LHS points (n, box.dim) in the box, SI units."""
    return box.from_unit01(unit_latin_hypercube(box.dim, n, seed))


def batch_seed(seed: int, batch: int) -> int:
    """Seed of the batch-th additional LHS batch drawn from a base seed (training loop)."""
    _check_n_seed(1, seed)
    return int(np.random.SeedSequence([int(seed), int(batch)]).generate_state(1)[0])
