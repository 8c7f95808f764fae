"""Closed-loop campaigns (issue 19): the autopilot flies every run (control/closed_loop.AutopilotLoop,
the loop of fly_closed_loop and of sim_node's lockstep), with the gyro errors of sensors.imu in
its rate feedback, each run's errors from its own seed."""
from __future__ import annotations

import numpy as np
import pytest

from hsv_rom_sim.campaign import load_campaign_config, run_campaign
from hsv_rom_sim.campaign.batches import SENSOR_STREAM, run_seeds
from hsv_rom_sim.campaign.report import summarize
from hsv_rom_sim.control.autopilot import gains_for
from hsv_rom_sim.control.closed_loop import fly_closed_loop, parse_steps
from hsv_rom_sim.sim.dynamics import load_dynamics
from hsv_rom_sim.sim.sensors import ImuErrorSpec

STEPS = ["theta,0.2,none,1.0", "phi,0.3,0.8,5.0"]
IMU = {"gyro_noise_density": 1e-4, "gyro_bias_sigma": 2e-3, "gyro_scale_factor": 0.01}
LOOP = {"steps": STEPS, "duration_s": 1.0, "rate_source": "imu"}


@pytest.fixture(scope="module")
def rom():
    return load_dynamics({"kind": "rom", "model_path": "envelope"})


def test_each_run_is_fly_closed_loop_with_its_sensor_seed_and_batches_do_not_matter(rom):
    """Run i of a closed-loop campaign with gyro errors flies as fly_closed_loop with the seed
    run_seeds(seed, i, stream=1) (to rounding: the batched and the single fixed step), and the
    same campaign in batches of 2 gives the bits of one batch (severe turbulence, fin biases)."""
    kw = {"model": "envelope", "runs": 5, "seed": 3, "keep_traces": 5, "closed_loop": LOOP,
          "sensors": {"imu": IMU}}
    res = run_campaign(load_campaign_config(kw), rom)
    seeds = run_seeds(3, np.arange(5), SENSOR_STREAM)
    g = gains_for(rom)
    for i in range(5):
        fl = fly_closed_loop(rom, g, parse_steps(STEPS), 1.0, 1e-3, rate_source="imu",
                             imu=ImuErrorSpec.from_mapping(IMU), imu_seed=int(seeds[i]))
        np.testing.assert_allclose(res.trace(i), fl.x[::10], rtol=0, atol=1e-9)
    assert np.ptp(res.runs.final_x[:, 9]) > 1e-4                         # the gyro errors moved phi
    more = {**kw, "air": {"turbulence": "severe"},
            "dispersions": {"fin_bias": {"dist": "normal", "sigma": 0.05, "unit": "deg"}}}
    one = run_campaign(load_campaign_config({**more, "batch_size": 5}), rom)
    split = run_campaign(load_campaign_config({**more, "batch_size": 2}), rom)
    np.testing.assert_array_equal(one.trace_x, split.trace_x)
    np.testing.assert_array_equal(one.runs.final_x, split.runs.final_x)


def test_closed_loop_rom_equals_the_plant_with_gyro_errors_and_a_dispersed_vehicle(rom):
    ref = load_dynamics({"kind": "reference", "model_path": "envelope"})
    cfg = load_campaign_config({"model": "envelope", "runs": 6, "seed": 4, "closed_loop": LOOP,
                                "sensors": {"imu": IMU}, "reference_check": {"runs": 2},
                                "dispersions": {"mass_scale": {"dist": "normal", "sigma": 0.03, "clip": 3}}})
    res = run_campaign(cfg, rom, ref)
    assert max(res.reference["max_norm_error"].values()) <= 0.05, res.reference["max_norm_error"]


def test_the_roll_gyro_bias_drives_the_final_roll_attitude(rom):
    """The roll loop has no integrator: a p bias b holds phi at -k_p b / k_phi, so with the bias
    spread on x only the sensitivity names the realised imu:gyro_bias_x as the driver of the
    final roll attitude (|rho| near 1), ahead of a small mass dispersion."""
    cfg = load_campaign_config({"model": "envelope", "runs": 16, "seed": 6,
                                "closed_loop": {**LOOP, "steps": ["theta,0.2,none,0.5"]},
                                "sensors": {"imu": {"gyro_bias_sigma": [2e-3, 0.0, 0.0]}},
                                "dispersions": {"mass_scale": {"dist": "normal", "sigma": 0.01}}})
    res = run_campaign(cfg, rom)
    assert set(res.samples) == {"mass_scale", "imu:gyro_bias_x"}
    d = summarize(res)["sensitivity"]["drivers"]["final phi"]
    assert d["quantity"] == "imu:gyro_bias_x" and abs(d["rho"]) > 0.9, d


@pytest.mark.parametrize("cfg, msg", [
    ({"closed_loop": LOOP, "maneuver": {"type": "tophat"}}, "maneuver, closed_loop: give one"),
    ({"closed_loop": LOOP, "dispersions": {"command_delay": {"dist": "uniform", "min": 0, "max": 0.01}}},
     r"dispersions\.command_delay"),
    ({"closed_loop": {**LOOP, "rate_source": "odometry"}, "sensors": {"imu": IMU}}, r"sensors\.imu"),
    ({"sensors": {"imu": IMU}}, r"sensors\.imu: .*rate_source: imu"),
    ({"closed_loop": {"steps": STEPS}}, r"closed_loop\.duration_s: required"),
    ({"closed_loop": {**LOOP, "steps": ["yaw,0.2,none,1.0"]}}, r"closed_loop\.steps\[0\]"),
    ({"closed_loop": {**LOOP, "control_every": 0}}, r"closed_loop\.control_every"),
    ({"closed_loop": LOOP, "sensors": {"imu": {"gyro_noise_density": -1.0}}}, r"sensors\.imu\.gyro_noise_density"),
    ({"closed_loop": LOOP, "sensors": {"gps": {}}}, r"sensors: unknown keys \['gps'\]"),
])
def test_bad_closed_loop_or_sensor_config_names_the_field(cfg, msg):
    with pytest.raises(ValueError, match=msg):
        load_campaign_config(cfg)


def test_the_cli_flies_the_shipped_closed_loop_config(tmp_path):
    """``monte_carlo config/campaign_closed_loop.yaml`` (vehicle dispersions, gyro errors,
    turbulence) end to end: exit 0, the realised gyro biases and the vehicle quantities in the
    sensitivity. The plant's check of the same campaign is the next test, on a shorter flight
    (the plant takes ~45 s of a 2-core host for this config's 4 s)."""
    import json
    from pathlib import Path

    from hsv_rom_sim.campaign.cli import main
    cfg = Path(__file__).resolve().parents[2] / "config" / "campaign_closed_loop.yaml"
    assert main([str(cfg), "--runs", "4", "--out", str(tmp_path), "--no-plots", "--reference-runs", "0"]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    rho = s["sensitivity"]["rho"]["final phi"]
    assert {"imu:gyro_bias_x", "mass_scale", "coeff_scale:L", "cg_x"} <= set(rho)
    assert s["closed_loop"]["rate_source"] == "imu" and s["sensors"]["imu"]["gyro_bias_sigma"] == [1e-3] * 3
    assert s["air"]["turbulence"] == "severe"


def test_the_cli_checks_the_shipped_closed_loop_campaign_against_the_plant(tmp_path):
    """The shipped closed-loop config with its flight shortened to 1.5 s (a pitch step at 0.3 s,
    a roll step at 0.8 s; the rest as shipped: severe turbulence, dispersed vehicles, the noisy
    biased gyro): ``--reference-runs 1`` flies run 0 by the reference plant too, and summary.json's
    reference check has ROM vs plant within eq. 16 max 5 %."""
    import json
    from pathlib import Path

    import yaml

    from hsv_rom_sim.campaign.cli import main
    shipped = Path(__file__).resolve().parents[2] / "config" / "campaign_closed_loop.yaml"
    cfg = yaml.safe_load(shipped.read_text())
    cfg["closed_loop"].update(duration_s=1.5, steps=["theta,0.3,none,2.0", "phi,0.8,none,5.0"])
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    assert main([str(short), "--runs", "2", "--out", str(out), "--no-plots", "--reference-runs", "1"]) == 0
    s = json.loads((out / "summary.json").read_text())
    err = s["reference_check"]["max_norm_error"]
    assert err and max(err.values()) <= 0.05, err
    assert s["air"]["turbulence"] == "severe" and s["dispersions"] and s["sensors"]["imu"]
