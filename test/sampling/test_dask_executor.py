"""Dask executor: same samples as the local executor; a killed worker loses and duplicates nothing."""
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from hsv_rom_sim.plants import SpringMassChain  # noqa: E402
from hsv_rom_sim.sampling import sample  # noqa: E402
from hsv_rom_sim.sampling.dask_executor import DaskExecutor, local_cluster  # noqa: E402

from plants_for_tests import SlowChain  # noqa: E402


@pytest.fixture(scope="module")
def client():
    cluster = local_cluster(2)
    c = distributed.Client(cluster)
    c.run(lambda: sys.path.insert(0, str(Path(__file__).parents[1] / "support")))
    yield c
    c.close()
    cluster.close()


def test_dask_samples_bit_identical_to_local(client, tmp_path):
    plant = SpringMassChain(8, 4)
    local = sample(plant, None, 4000, 11, "jacobians", executor={"type": "local", "workers": 2},
                   chunk_size=500)
    dask = sample(plant, None, 4000, 11, "jacobians", executor=DaskExecutor(client=client),
                  chunk_size=500, store_dir=tmp_path)
    for name in ("X", "U", "Xdot", "A", "B", "index"):
        assert np.array_equal(getattr(local, name), getattr(dask, name)), name
    assert len(list(tmp_path.glob("chunk_*.sha256"))) == 8


def test_killed_worker_loses_and_duplicates_no_chunk(client, tmp_path):
    plant = SlowChain(delay_s=0.15, n_masses=3, order=3)
    pids = list(client.run(os.getpid).values())
    seen: list[int] = []

    def progress(done, total, text):
        if text.startswith("chunk"):
            seen.append(int(text.split()[1]))

    def killer():
        time.sleep(1.0)
        os.kill(pids[0], signal.SIGKILL)

    threading.Thread(target=killer, daemon=True).start()
    got = sample(plant, None, 1500, 5, "jacobians", executor=DaskExecutor(client=client),
                 chunk_size=50, store_dir=tmp_path, progress=progress)
    assert sorted(seen) == list(range(30)), "every chunk exactly once"
    ref = sample(SlowChain(delay_s=0.0, n_masses=3, order=3), None, 1500, 5, "jacobians",
                 executor="serial", chunk_size=50)
    assert np.array_equal(got.A, ref.A) and np.array_equal(got.Xdot, ref.Xdot)
    new_pids = list(client.run(os.getpid).values())
    assert pids[0] not in new_pids, "the worker must really have been killed"
