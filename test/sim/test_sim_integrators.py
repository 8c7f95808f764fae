"""Fixed-step RK4 (single, batched, simulator with envelope policies) and adaptive RK45."""
import math

import numpy as np
import pytest

from hsv_rom_sim.plants.chain import SpringMassChain
from hsv_rom_sim.sim.actuator import FinActuator
from hsv_rom_sim.sim.dynamics import PlantDynamics
from hsv_rom_sim.sim.envelope import Envelope
from hsv_rom_sim.sim.integrators import (FixedStepSim, StepStatus, integrate_rk45, rk4_step,
                                         rk4_step_batch, simulate_rk4, simulate_rk4_batch)
from hsv_rom_sim.sim.maneuvers import SineSweep, TopHat


@pytest.fixture(scope="module")
def chain():
    return PlantDynamics(SpringMassChain(n_masses=4, order=3))


def _x0(n=4, d=0.8):
    x0 = np.zeros(2 * n)
    x0[n - 1] = d
    return x0


def test_rk4_step_equals_taylor_polynomial_for_linear_system():
    rng = np.random.default_rng(1)
    A = rng.normal(size=(5, 5))
    B = rng.normal(size=(5, 2))
    x = rng.normal(size=5)
    u = rng.normal(size=2)
    h = 0.05
    got = rk4_step(lambda x, u: A @ x + B @ u, x, u, h)
    # RK4 on x' = A x + b is the 4th-order Taylor polynomial of the exact flow
    b = B @ u
    hA = h * A
    eye = np.eye(5)
    P = eye + hA + hA @ hA / 2 + hA @ hA @ hA / 6 + hA @ hA @ hA @ hA / 24
    Q = h * (eye + hA / 2 + hA @ hA / 6 + hA @ hA @ hA / 24)
    np.testing.assert_allclose(got, P @ x + Q @ b, rtol=1e-13, atol=1e-13)


def test_rk4_fourth_order_convergence_against_rk45(chain):
    sched = TopHat(base=[0.0], amplitude=0.5, duration_s=2.0, start_s=0.5, width_s=1.0)
    ref = integrate_rk45(chain, _x0(), sched, 2.0, fins0=[0.0], rtol=1e-12, atol=1e-14, t_eval=[2.0])
    errs = []
    for dt in (0.02, 0.01, 0.005):
        tr = simulate_rk4(chain, _x0(), sched, dt, t_final=2.0, fins0=[0.0])
        assert tr.t[-1] == pytest.approx(2.0, abs=0)
        errs.append(np.abs(tr.x[-1] - ref.x[-1]).max())
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 12) and np.all(ratios < 20), (errs, ratios)
    assert errs[-1] < 1e-8


def test_time_is_k_dt_without_drift(chain):
    tr = simulate_rk4(chain, _x0(), None, 0.001, n_steps=3000, fins0=[0.0])
    assert tr.t[-1] == 3000 * 0.001
    np.testing.assert_array_equal(tr.t, np.arange(3001) * 0.001)


def test_batch_matches_single_runs(chain):
    rng = np.random.default_rng(2)
    X0 = rng.uniform(-0.5, 0.5, size=(6, 8))
    cmds = rng.uniform(-1, 1, size=(40, 6, 1))
    tb = simulate_rk4_batch(chain, X0, cmds, 0.01, n_steps=40, fins0=[0.0])
    assert tb.x.shape == (41, 6, 8)
    for i in range(6):
        ts = simulate_rk4(chain, X0[i], cmds[:, i, :], 0.01, n_steps=40, fins0=[0.0])
        np.testing.assert_allclose(tb.x[:, i], ts.x, rtol=0, atol=1e-13)
    # one batched step is the single step row by row
    one = rk4_step_batch(chain.rates, X0, cmds[0], 0.01)
    np.testing.assert_allclose(one[3], rk4_step(chain.rate, X0[3], cmds[0, 3], 0.01), atol=1e-15)


def test_schedule_callable_and_command_array_agree(chain):
    sched = SineSweep(base=[0.1], amplitude=0.3, duration_s=1.0, start_s=0.1, sweep_s=0.8,
                      f0_hz=1, f1_hz=5)
    a = simulate_rk4(chain, _x0(), sched, 0.002, t_final=1.0, fins0=[0.1])
    b = simulate_rk4(chain, _x0(), sched(np.arange(500) * 0.002), 0.002, n_steps=500, fins0=[0.1])
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.cmd, b.cmd)


def test_fins_update_before_the_step_and_are_held(chain):
    act = FinActuator(rate_limit_rad_s=10.0)
    tr = simulate_rk4(chain, _x0(), np.ones((5, 1)), 0.01, n_steps=5, fins0=[0.0], actuator=act)
    np.testing.assert_allclose(tr.fins[:, 0], [0, 0.1, 0.2, 0.3, 0.4, 0.5], atol=1e-15)
    np.testing.assert_allclose(tr.fin_rate[1:, 0], 10.0)
    # the first step integrates with the new fin position 0.1 held
    x1 = rk4_step(chain.rate, _x0(), np.array([0.1]), 0.01)
    np.testing.assert_array_equal(tr.x[1], x1)


def test_envelope_policies(chain):
    env_box = chain.box
    x0 = _x0(d=1.4)       # last mass near the 1.5 m edge of the default box, pushed outward
    cmds = np.full((400, 1), 1.0)
    warn = simulate_rk4(chain, x0, cmds, 0.01, n_steps=400, fins0=[0.0],
                        envelope=Envelope(env_box, chain.state_names, chain.input_names, "warn"))
    inside = Envelope(env_box, chain.state_names, chain.input_names).inside(warn.x, warn.fins)
    assert not inside.all(), "the test run must leave the box"
    first_out = int(np.argmin(inside))
    assert warn.status == StepStatus.OUTSIDE and warn.x.shape[0] == 401
    hold = simulate_rk4(chain, x0, cmds, 0.01, n_steps=400, fins0=[0.0],
                        envelope=Envelope(env_box, chain.state_names, chain.input_names, "hold"))
    assert hold.status == StepStatus.HELD
    assert hold.x.shape[0] == first_out          # ends at the last state inside
    np.testing.assert_array_equal(hold.x, warn.x[:first_out])
    stop = simulate_rk4(chain, x0, cmds, 0.01, n_steps=400, fins0=[0.0],
                        envelope=Envelope(env_box, chain.state_names, chain.input_names, "stop"))
    assert stop.status == StepStatus.STOPPED
    assert stop.x.shape[0] == first_out + 1      # keeps the first state outside
    np.testing.assert_array_equal(stop.x, warn.x[:first_out + 1])


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_divergence_is_caught_and_state_kept():
    def rate(x, u):
        return x * x                              # blows up in finite time from x0 = 1 (t = 1)
    sim = FixedStepSim(rate, 0.25, np.array([1.0]), np.zeros(1))
    statuses = [sim.step(np.zeros(1)) for _ in range(40)]
    assert StepStatus.DIVERGED in statuses
    assert np.isfinite(sim.x).all()


def test_rk45_with_lagged_actuator_matches_fine_rk4(chain):
    act = FinActuator(position_limit_rad=0.6, rate_limit_rad_s=5.0, time_constant_s=0.05)
    sched = TopHat(base=[0.0], amplitude=1.0, duration_s=1.5, start_s=0.25, width_s=0.5)
    ref = integrate_rk45(chain, _x0(), sched, 1.5, fins0=[0.0], actuator=act, rtol=1e-10,
                         atol=1e-12, t_eval=[1.5])
    fine = simulate_rk4(chain, _x0(), sched, 1e-4, t_final=1.5, fins0=[0.0], actuator=act)
    # the discrete actuator is first order accurate in dt against the continuous one
    assert np.abs(fine.x[-1] - ref.x[-1]).max() < 1e-3
    assert ref.fins[-1, 0] == pytest.approx(0.0, abs=1e-3)
    with pytest.raises(ValueError, match="time_constant_s"):
        integrate_rk45(chain, _x0(), sched, 1.0, fins0=[0.0], actuator=FinActuator(rate_limit_rad_s=1.0))


def test_rk45_restarts_at_breakpoints(chain):
    sched = TopHat(base=[0.0], amplitude=0.5, duration_s=2.0, start_s=0.5, width_s=1.0)
    tr = integrate_rk45(chain, _x0(), sched, 2.0, fins0=[0.0], t_eval=np.linspace(0, 2, 21))
    np.testing.assert_array_equal(tr.info["breakpoints"], [0.5, 1.5])
    np.testing.assert_allclose(tr.t, np.linspace(0, 2, 21))
    assert tr.fins[5, 0] == 0.5 and tr.fins[15, 0] == 0.0 and tr.fins[4, 0] == 0.0


def test_bad_dt_names_the_field():
    with pytest.raises(ValueError, match="dt"):
        FixedStepSim(lambda x, u: x, -1.0, np.zeros(1), np.zeros(1))
    with pytest.raises(ValueError, match="t_final"):
        simulate_rk4(lambda x, u: x, np.zeros(1), None, 0.1, t_final=math.nan, fins0=[0.0])


def test_run_in_blocks_equals_step_by_step_bit_for_bit():
    """FixedStepSim.run (one compiled call per block for a compiled model, as fly_closed_loop
    takes the steps between two control steps) leaves the same bits as step() one at a time."""
    from hsv_rom_sim.sim.dynamics import load_dynamics
    dyn = load_dynamics({"kind": "rom", "model_path": "envelope"})
    xt, ut = (np.asarray(a, dtype=float) for a in dyn.trim)
    K = 200
    t = np.arange(K) * 1e-3
    cmds = ut + np.radians(1.0) * np.outer(np.sin(2 * np.pi * 3 * t), [1.0, -1.0, 0.5, 0.0])
    one = FixedStepSim(dyn, 1e-3, xt, ut)
    X1 = [one.x]
    for c in cmds:
        assert one.step(c) == StepStatus.OK
        X1.append(one.x)
    blocks = FixedStepSim(dyn, 1e-3, xt, ut)
    X = np.empty((K + 1, xt.size))
    F = np.empty((K + 1, ut.size))
    k = 0
    for n in (1, 5, 7, 37, 150):
        status, taken = blocks.run(cmds[k:k + n], X[k:k + n + 1], F[k:k + n + 1])
        assert (status, taken) == (StepStatus.OK, n)
        k += n
    assert k == K and blocks.k == one.k == K and blocks.t == one.t
    np.testing.assert_array_equal(X, np.array(X1))
    np.testing.assert_array_equal(blocks.x, one.x)
    np.testing.assert_array_equal(blocks.fins, one.fins)
    np.testing.assert_array_equal(blocks.fin_rate, one.fin_rate)


def test_a_recorded_state_rate_is_the_next_step_s_first_stage_with_the_same_bits():
    """The stepper records x_dot after every step (realtime/loop.py): on the numpy path, with the
    fins held, the next RK4 step takes it as its first stage (4 rate calls a step and record, not
    5); a command that moves the fins, or a state changed in between, is evaluated afresh; the
    trajectory is bit-identical to a run that never asks for x_dot."""
    A = np.array([[0.0, 1.0], [-4.0, -0.3]])
    calls = []

    def rate(x, u):
        calls.append(1)
        return A @ x + np.array([0.0, np.sin(u[0]) + x[0] ** 3])

    cmds = [np.array([0.1 * (k >= 20) - 0.05 * (k >= 60)]) for k in range(100)]

    def fly(record: bool):
        sim = FixedStepSim(rate, 1e-2, np.array([0.3, -0.1]), np.zeros(1))
        rows = []
        for k, c in enumerate(cmds):
            sim.step(c)
            if record:
                rows.append((sim.x.copy(), sim.fins.copy(), sim.state_rate()))
            if k == 70:
                sim.x = sim.x + 1e-3                   # a state set between two steps
        return sim, rows

    calls.clear()
    plain, _ = fly(False)
    assert len(calls) == 4 * len(cmds)
    calls.clear()
    recorded, rows = fly(True)
    # fresh first stages: the first step, the fins moving at k = 20 and 60, the state set at 70
    assert len(calls) == 4 * len(cmds) + 4
    assert np.array_equal(recorded.x, plain.x) and np.array_equal(recorded.fins, plain.fins)
    for x, f, xd in rows[::7]:
        assert np.array_equal(xd, rate(x, f))
