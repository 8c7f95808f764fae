"""sim_node's message filling (sim_messages), without a node: only the messages someone
receives are filled, and the IMU's error sequence does not depend on who listens."""
import numpy as np

from hsv_rom_sim.frames import STATE_NAMES
from hsv_rom_sim.ros.sim_messages import PARTS, StateMessages, state_arrays
from hsv_rom_sim.sim.sensors import ImuErrorSpec, ImuModel

RIGID = np.arange(12)
FINS = ["fin1", "fin2", "fin3", "fin4"]


def _messages(imu_errors: bool = False) -> StateMessages:
    m = StateMessages.create("odom", "base_link", STATE_NAMES, STATE_NAMES[12:], FINS)
    if imu_errors:
        spec = ImuErrorSpec.from_mapping({"gyro_noise_density": 0.001, "gyro_bias": 0.01})
        m.add_imu_errors(ImuModel(spec, 0.01, [7]))
    return m


def _states(n: int = 20) -> list:
    rng = np.random.default_rng(2)
    out = []
    for _ in range(n):
        x, xdot = rng.normal(size=16) * 0.1, rng.normal(size=16)
        fins, fin_rate = rng.normal(size=4) * 0.01, rng.normal(size=4) * 0.1
        out.append((x, fins, fin_rate, state_arrays(x, xdot, fins, fin_rate, RIGID, "enu")))
    return out


def test_only_the_named_parts_are_filled_and_each_as_in_a_full_fill():
    full, part = _messages(), _messages()
    for k, (x, fins, fin_rate, a) in enumerate(_states(3)):
        full.fill(1000 * (k + 1), a, x, fins, fin_rate)
        part.fill(1000 * (k + 1), a, x, fins, fin_rate, {"odom"})
    assert part.odom == full.odom and full.odom.header.stamp.nanosec == 3000
    for k in PARTS - {"odom"}:                       # untouched: as created
        assert getattr(part, k) != getattr(full, k), k
    assert part.modal.header.stamp.nanosec == 0 and len(part.modal.position) == 0


def test_imu_error_sequence_does_not_depend_on_who_listens():
    """A seeded IMU error model is advanced for every state, filled or not: a run with an imu
    subscriber and one without (imu not among the parts) measure the same values."""
    listened, unheard = _messages(imu_errors=True), _messages(imu_errors=True)
    for k, (x, fins, fin_rate, a) in enumerate(_states()):
        listened.fill(k, a, x, fins, fin_rate, PARTS)
        unheard.fill(k, a, x, fins, fin_rate, {"odom"} if k < 10 else PARTS)
    assert listened.imu == unheard.imu and listened.imu_truth == unheard.imu_truth
    assert listened.imu.angular_velocity != listened.imu_truth.angular_velocity


def test_a_non_finite_state_gives_nothing_to_publish():
    x, fins, fin_rate, _ = _states(1)[0]
    xdot = np.zeros(16)
    for i in range(3):                                # an Inf or a NaN in x, the fins or their rates
        args = [x.copy(), fins.copy(), fin_rate.copy()]
        args[i][1] = np.inf if i != 1 else np.nan
        for frame in ("enu", "ned"):
            assert state_arrays(args[0], xdot, args[1], args[2], RIGID, frame) is None
    fast = xdot.copy()
    fast[0] = np.inf                                  # a rate that makes the specific force infinite
    assert state_arrays(x, fast, fins, fin_rate, RIGID, "enu") is None
    assert state_arrays(x, xdot, fins, fin_rate, RIGID, "enu") is not None
