"""Each campaign metric against a hand-computed case (small synthetic runs and rows)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from ftcfmu.orchestration.campaign_metrics import METRIC_COLUMNS, roc, scenario_row, summarize

NAMES = (["time"] + [f"plant.y[{i}]" for i in range(1, 5)] + [f"plant.x[{i}]" for i in range(1, 5)]
         + [f"uio.r_norm[{j}]" for j in (1, 2)] + [f"uio.alarm[{j}]" for j in (1, 2)]
         + [f"uio.gamma_hat[{j}]" for j in (1, 2)] + ["uio.detection_time", "ctrl.activation_time"])


def run_array(n=11, h=0.1):
    """A synthetic 'run': t = 0..1 s, every column zero, events -1 (never)."""
    res = np.zeros(n, dtype=[(c, float) for c in NAMES])
    res["time"] = np.arange(n) * h
    res["uio.detection_time"] = -1.0
    res["ctrl.activation_time"] = -1.0
    return res


def test_row_of_a_detected_isolated_fault():
    r = run_array()
    # fault on actuator 2 at 0.5 s; residual 2 rises at 0.6 s, alarm 2 latched from 0.6 s
    r["uio.r_norm[2]"] = [0, 0.1, 0, 0, 0, 0, 3, 4, 2, 2, 2]
    r["uio.r_norm[1]"] = [0.2] * 11
    r["uio.alarm[2]"][6:] = 1
    r["uio.detection_time"][6:] = 0.6
    r["uio.gamma_hat[2]"] = [0, 0, 0, 0, 0, 0, 0.3, 0.71, 0.69, 0.705, 0.702]  # true 0.7, band 1 % = 0.007
    r["ctrl.activation_time"][9:] = 0.9
    r["plant.x[3]"] = 0.25  # reference x: 0, so final error = 0.25
    r["plant.y[1]"][9:] = [3.0, 4.0]  # from the activation on: rms over y[9:], 4 outputs
    ref_y = np.zeros((11, 4))
    row = scenario_row(r, np.zeros(4), ref_y, [2], [0.0, 0.7], onset=0.5, ramp=0.0, max_delay=0.2, band=0.01)
    assert row["fault_actuators"] == "2" and row["isolated"] == "2" and row["isolation_correct"] is True
    assert row["detection_time_s"] == 0.6 and row["detection_delay_s"] == pytest.approx(0.1, abs=1e-15)
    assert row["detected"] is True and row["false_alarm"] is False
    assert row["gamma_hat_final_2"] == 0.702 and row["gamma_error_final_2"] == pytest.approx(0.002, abs=1e-15)
    assert row["gamma_error_final_1"] == 0.0
    # |err| <= 0.007 for good from t = 0.9 s (0.705 - 0.7 = 0.005; 0.69 is out): 0.4 s after the onset
    assert row["gamma_settling_after_fault_s"] == pytest.approx(0.4, abs=1e-12)
    assert row["activation_time_s"] == 0.9
    assert row["tracking_error_final"] == 0.25
    assert row["tracking_error_rms"] == pytest.approx(math.sqrt((9 + 16) / 8), rel=1e-15)
    assert row["max_residual_before_onset_2"] == 0.1 and row["max_residual_after_onset_2"] == 4.0
    assert row["max_residual_before_onset_1"] == 0.2 == row["max_residual_after_onset_1"]


def test_row_of_a_late_alarm_and_a_false_alarm():
    r = run_array()
    r["uio.alarm[1]"][9:] = 1
    r["uio.detection_time"][9:] = 0.9
    late = scenario_row(r, np.zeros(4), np.zeros((11, 4)), [2], [0, 0.7], 0.5, 0.0, max_delay=0.2, band=0.01)
    assert late["detected"] is False and late["detection_delay_s"] == pytest.approx(0.4)  # later than 0.2 s
    assert late["isolated"] == "1" and late["isolation_correct"] is False
    assert late["gamma_settling_after_fault_s"] is None  # gamma_hat 0 never reaches 0.7
    early = scenario_row(r, np.zeros(4), np.zeros((11, 4)), [2], [0, 0.7], 0.95, 0.0, 0.2, 0.01)
    assert early["false_alarm"] is True and early["detected"] is False and early["detection_delay_s"] is None
    free = scenario_row(r, np.zeros(4), np.zeros((11, 4)), [], [0, 0], 0.5, 0.0, 0.2, 0.01)
    assert free["false_alarm"] is True and free["fault_actuators"] == "" and free["detected"] is None
    assert free["max_residual_after_onset_1"] is None  # fault-free: the whole run counts as "before"


def row(sid, fault="", isolated="", detected=None, delay=None, fa=False, g1=0.0, g2=0.0, act=None, onset="2.0",
        track=0.0, before=(0.0, 0.0), after=(None, None), status="ok", **factors):
    r = {c: None for c in METRIC_COLUMNS}
    r.update(scenario_id=sid, status=status, fault_actuators=fault, isolated=isolated, detected=detected,
             detection_delay_s=delay, false_alarm=fa, isolation_correct=(isolated == fault) if fault else None,
             gamma_error_final_1=g1, gamma_error_final_2=g2, activation_time_s=act, onset=onset,
             tracking_error_final=track, max_residual_before_onset_1=before[0],
             max_residual_before_onset_2=before[1], max_residual_after_onset_1=after[0],
             max_residual_after_onset_2=after[1], **factors)
    return r


def test_aggregates_of_hand_made_rows():
    rows = [
        row("a", "1", "1", True, 0.01, g1=0.01, act=2.5, track=1.0, after=(5.0, 0.0), m="0.2"),
        row("b", "2", "2", True, 0.03, g2=0.03, act=2.1, track=3.0, after=(0.0, 3.0), m="0.2"),
        row("c", "1+2", "1", True, 0.02, g1=0.02, g2=0.04, act=None, track=2.0, after=(2.0, 1.0), m="0.7"),
        row("d", "2", "", False, None, g2=0.5, track=4.0, after=(0.0, 0.5), m="0.7"),
        row("e", fa=True, before=(2.5, 0.1), m=""),
        row("f", before=(0.2, 0.1), m=""),
        row("g", status="failed", m="0.7"),
    ]
    stop = {r["scenario_id"]: 7.2 for r in rows}
    s = summarize(rows, ["m"], stop, wall_s=10.0)
    assert s["scenarios"] == 7 and s["failed"] == 1
    assert s["false_alarm_rate"] == 0.5
    assert s["false_alarms_per_hour"] == pytest.approx(1 / (2 * 7.2 / 3600))  # 250 per hour
    assert s["missed_detection_rate"] == 0.25
    d = s["detection_delay_s"]
    assert d["mean"] == pytest.approx(0.02) and d["median"] == pytest.approx(0.02) and d["max"] == 0.03
    assert d["p95"] == pytest.approx(0.02 + 0.9 * 0.01)  # linear interpolation between 0.02 and 0.03
    assert s["isolation_accuracy"] == 0.5
    assert s["confusion"] == {"1": {"1": 1}, "1+2": {"1": 1}, "2": {"2": 1, "none": 1}}
    g = s["gamma_error_final"]  # faulty actuators only: 0.01, 0.03, 0.02, 0.04, 0.5
    assert g["mean"] == pytest.approx(0.6 / 5) and g["max"] == 0.5
    assert s["activation_delay_s"]["mean"] == pytest.approx((0.5 + 0.1) / 2)
    assert s["tracking_error_final"]["max"] == 4.0 and s["tracking_error_final"]["mean"] == pytest.approx(10 / 6)
    assert s["wall_s"] == 10.0 and s["scenarios_per_s"] == 0.7
    by = s["by_factor"]["m"]
    assert by["0.2"]["isolation_accuracy"] == 1.0 and by["0.7"]["missed_detection_rate"] == 0.5
    assert by["0.7"]["failed"] == 1


def test_roc_from_the_residual_peaks():
    rows = [row("a", "1", after=(5.0, 0.0)), row("b", "2", after=(0.0, 3.0)), row("c", "2", after=(0.5, 1.0)),
            row("e", before=(2.5, 0.1)), row("f", before=(0.2, 0.1))]
    pts = roc(rows)
    assert pts[0]["threshold"] == pytest.approx(0.1) and pts[-1]["threshold"] == pytest.approx(10.0)
    for p in pts:  # counted by hand from the peaks: faulty 5, 3, 1; fault-free 2.5, 0.2
        th = p["threshold"]
        assert p["detection_rate"] == sum(x > th for x in (5.0, 3.0, 1.0)) / 3
        assert p["false_alarm_rate"] == sum(x > th for x in (2.5, 0.2)) / 2
    rates = [p["detection_rate"] for p in pts]
    assert rates == sorted(rates, reverse=True) and rates[0] == 1.0 and rates[-1] == 0.0
