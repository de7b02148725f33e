"""Simultaneous and sequential faults on both actuators (core loop, noise-free).

Independent facts: a fault that starts at t_f changes y from the next sample
on, so each bank observer's alarm latches at t_f + h (within one sample of its
own onset); both gamma_hat converge to the true losses (eq. 24 is exact on
the ZOH model one sample after the fault); the accommodated loop returns to
the fault-free disturbed trajectory.  The per-actuator activation is checked
on hand-fed sequences (a second fault after a first reconfiguration).
"""
import numpy as np
import pytest

from ftcfmu.components.closed_loop import paper_closed_loop
from ftcfmu.components.pim import Activation, ActivationConfig
from ftcfmu.components.plant import ActuatorFault

H = 1e-3
STOP = 6.0


@pytest.fixture(scope="module")
def fault_free():
    return paper_closed_loop(STOP, fault=False)[0]


@pytest.mark.parametrize("onsets", [(2.0, 2.0), (2.0, 3.0), (3.0, 2.5)])
def test_each_fault_detected_estimated_and_accommodated(onsets, fault_free):
    gammas = (0.5, 0.7)
    faults = tuple(ActuatorFault(i, g, t0) for i, (g, t0) in enumerate(zip(gammas, onsets)))
    r, _ = paper_closed_loop(STOP, faults=faults)
    for i, (g, t0) in enumerate(zip(gammas, onsets)):
        assert t0 < r.alarm_times[i] <= t0 + H + 1e-12, (i, r.alarm_times)
        k = int(round((t0 + 0.1) / H))  # within 1 % from 0.1 s after its own onset on
        assert np.all(np.abs(r.gamma_hat[k:-1, i] - g) <= 0.01 * g), i
        assert r.activation_times[i] > r.alarm_times[i]  # each accommodated after its own alarm
    assert r.detection_time == min(r.alarm_times)
    assert r.activation_time == min(r.activation_times)
    assert r.isolated[-2] == -1 and np.all(r.alarms[-2] == 1)
    assert np.max(np.abs(r.x[-1] - fault_free.x[-1])) < 1e-2


def test_second_fault_after_first_reconfiguration_is_accommodated_in_turn():
    act = Activation(ActivationConfig(test="settled", window=0.005, delta_settle=1e-3), 2, H)
    st = act.initial_state()
    iso1, both = np.array([1.0, 0.0]), np.array([1.0, 1.0])
    for k in range(10):  # actuator 1 isolated with a steady gamma: active at the 5th sample
        st = act.step(st, k * H, np.array([0.5, 0.0]), iso1)
    assert st[act.layout.active_i].tolist() == [1.0, 0.0] and st[act.layout.t_act_i][0] == pytest.approx(4 * H)
    t_first = st[act.layout.t_act]
    for k in range(10, 14):  # actuator 2 isolated too: its own window is not full yet
        st = act.step(st, k * H, np.array([0.5, 0.7]), both)
    assert st[act.layout.active_i][1] == 0.0
    st = act.step(st, 14 * H, np.array([0.5, 0.7]), both)
    assert st[act.layout.active_i].tolist() == [1.0, 1.0]
    assert st[act.layout.t_act_i][1] == pytest.approx(14 * H) and st[act.layout.t_act] == t_first
