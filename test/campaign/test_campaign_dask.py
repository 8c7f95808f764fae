"""Campaigns on a Dask cluster: the same bits as in this process; a killed worker loses and
duplicates no batch; the executor named in the configuration starts and stops its own cluster."""
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from hsv_rom_sim.campaign import load_campaign, load_campaign_config, run_campaign  # noqa: E402
from hsv_rom_sim.plants import SpringMassChain  # noqa: E402
from hsv_rom_sim.sampling.dask_executor import DaskExecutor, local_cluster  # noqa: E402
from hsv_rom_sim.sim.dynamics import load_dynamics  # noqa: E402

HERE = Path(__file__).resolve().parents[1] / "support"      # plants_for_tests, for the workers
from plants_for_tests import SlowChain  # noqa: E402

PER_RUN = ("seeds", "final_x", "peak_abs_dev", "left_box", "first_exit_s", "exit_mask", "diverged", "done")
MANEUVER = {"type": "tophat", "amplitude_deg": 30.0, "start_s": 0.05, "width_s": 0.15, "duration_s": 0.3}
DISP = {"v3": {"dist": "uniform", "min": -2.0, "max": 2.0}, "x1": {"dist": "normal", "sigma": 0.05},
        "command_scale": {"dist": "normal", "sigma": 0.1}}


def _spec(plant, **extra):
    box = SpringMassChain(n_masses=3, order=3, position_range_m=0.35).default_box()
    return {"kind": "plant", "plant": plant.spec(), "envelope_box": box.to_dict(), **extra}


def _cfg(**kw):
    base = {"runs": 200, "seed": 5, "step_rate_hz": 200, "decimation": 2, "maneuver": MANEUVER,
            "dispersions": DISP, "batch_size": 50, "keep_traces": 30}
    base.update(kw)
    return load_campaign_config(base, units={"x1": "m", "v3": "m/s"})


def _assert_same(a, b):
    for name in PER_RUN:
        assert np.array_equal(getattr(a.runs, name), getattr(b.runs, name), equal_nan=True), name
    for group in ("x", "fins"):
        for k in ("count", "sum", "sumsq", "min", "max"):
            assert np.array_equal(getattr(a.stats[group], k), getattr(b.stats[group], k)), (group, k)
    assert np.array_equal(a.trace_rows, b.trace_rows)
    assert np.array_equal(a.trace_x, b.trace_x) and np.array_equal(a.trace_fins, b.trace_fins)
    for k, v in a.samples.items():
        assert np.array_equal(v, b.samples[k]), k


@pytest.fixture(scope="module")
def client():
    cluster = local_cluster(2)
    c = distributed.Client(cluster)
    c.run(lambda: sys.path.insert(0, str(HERE)))
    yield c
    c.close()
    cluster.close()


def test_dask_campaign_bit_identical_to_local(client, tmp_path):
    spec = _spec(SpringMassChain(n_masses=3, order=3))
    dyn = load_dynamics(spec)
    cfg = _cfg()
    local = run_campaign(cfg, dyn)
    dask = run_campaign(cfg, dyn, executor=DaskExecutor(client=client), dynamics_spec=spec, out_dir=tmp_path)
    assert 0 < local.runs.left_box.sum() < cfg.runs, "some runs must leave the box (exit flags compared)"
    _assert_same(local, dask)
    assert len(list((tmp_path / "runs").glob("part_*.npz"))) == cfg.n_batches
    _assert_same(local, load_campaign(tmp_path))
    # the dynamics object itself (no spec) is sent to each worker once: the same bits again
    _assert_same(local, run_campaign(cfg, dyn, executor=DaskExecutor(client=client)))


def test_killed_worker_loses_and_duplicates_no_batch(client):
    slow = _spec(SlowChain(delay_s=0.002, n_masses=3, order=3), plant_modules=["plants_for_tests"])
    cfg = _cfg(runs=400, batch_size=25)
    pids = list(client.run(os.getpid).values())
    seen: list[str] = []

    def killer():
        time.sleep(1.0)
        os.kill(pids[0], signal.SIGKILL)

    threading.Thread(target=killer, daemon=True).start()
    got = run_campaign(cfg, load_dynamics(slow), executor=DaskExecutor(client=client), dynamics_spec=slow,
                       progress=lambda done, total, text: seen.append(text))
    assert got.wall_s > 1.5, "the kill must land mid-campaign"
    assert sorted(int(t.split()[1]) for t in seen) == list(range(16)), "every batch exactly once"
    fast = _spec(SlowChain(delay_s=0.0, n_masses=3, order=3), plant_modules=["plants_for_tests"])
    _assert_same(got, run_campaign(cfg, load_dynamics(fast)))
    new_pids = list(client.run(os.getpid).values())
    assert pids[0] not in new_pids, "the worker must really have been killed"


def test_executor_from_the_configuration_starts_its_own_cluster():
    spec = _spec(SpringMassChain(n_masses=3, order=3))
    dyn = load_dynamics(spec)
    cfg = _cfg(runs=30, batch_size=10, executor={"type": "dask", "workers": 1})
    res = run_campaign(cfg, dyn, dynamics_spec=spec)
    assert res.info["executor"] == "DaskExecutor (1 workers)"
    _assert_same(res, run_campaign(_cfg(runs=30, batch_size=10), dyn))
