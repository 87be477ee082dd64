"""The real-time session (app.session): pacing, impulses at their steps, controls, live scores."""

from __future__ import annotations

import numpy as np
import pytest

from app.loop import Controls, ImpulseQueue, pace
from app.session import SyncTracker
from corob import units


# --------------------------------------------------------------------------------------
# Pacing: when to compute decision j


def test_a_decision_waits_until_its_interval_and_the_input_latency_are_over():
    p = pace(0, t0=100.0, now=100.05, latency_s=0.02)
    assert p.sleep_s == pytest.approx(0.07) and p.behind_s == 0 and not p.resync
    p = pace(9, t0=100.0, now=100.2)
    assert p.sleep_s == pytest.approx(0.8)


def test_falling_behind_is_reported_and_far_behind_re_anchors():
    p = pace(0, t0=0.0, now=0.13)
    assert p.sleep_s == 0 and p.behind_s == pytest.approx(0.03) and not p.resync
    assert pace(0, t0=0.0, now=0.7, resync_s=0.5).resync


# --------------------------------------------------------------------------------------
# Impulses at the CPG step each onset falls in


def test_each_onset_becomes_an_impulse_at_its_own_step():
    q = ImpulseQueue()
    step = units.STEP_S
    q.push([0.0, 3 * step, 11 * step + 1e-4, 12 * step, 30 * step])
    out = np.zeros(12)
    used = q.take(0, out)
    assert np.flatnonzero(out).tolist() == [0, 3, 11] and len(used) == 3
    q.take(1, out)
    assert np.flatnonzero(out).tolist() == [0]  # step 12 is step 0 of decision 1
    q.take(2, out)
    assert np.flatnonzero(out).tolist() == [30 - 24]
    assert q.late == 0 and q.total == 5


def test_an_onset_that_arrives_after_its_step_is_applied_next_and_counted_late():
    q = ImpulseQueue()
    out = np.zeros(12)
    q.take(0, out)
    q.push([5 * units.STEP_S])  # belonged to decision 0, which is already computed
    q.take(1, out)
    assert out[0] == 1 and q.late == 1


# --------------------------------------------------------------------------------------
# Controls


def test_control_keys_change_drive_direction_and_switches():
    c = Controls()
    assert c.apply("up") == "I_DC 0.55" and c.apply("down") == "I_DC 0.50"
    assert c.apply("right") == "theta_C +0.010" and c.theta_c == pytest.approx(0.01)
    assert c.apply("s") == "stimulus off" and not c.stimulus_on
    assert c.apply("p") == "paused" and c.paused
    c.apply("r")
    assert c.reset_requested
    assert c.apply("x") is None
    for _ in range(100):
        c.apply("down")
    assert c.i_dc == 0.0  # clamped, never negative


# --------------------------------------------------------------------------------------
# Live scores


def _locked_trace(period_steps, steps, phase=0.0):
    k = np.arange(steps)
    u = np.zeros((steps, 4, 3))
    for limb, off in enumerate((0.0, 0.5, 0.5, 0.0)):
        u[:, limb, 0] = 1.0 + np.sin(2 * np.pi * (k / period_steps + off) + phase)
        u[:, limb, 1] = 1.0 + np.cos(2 * np.pi * (k / period_steps + off) + phase)
    return u


def test_sync_tracker_finds_the_gait_period_and_a_1_to_1_lock():
    tr = SyncTracker(window_s=8.0)
    period = 30
    u = _locked_trace(period, 1200)
    onsets = np.arange(0, 1200, period) * units.STEP_S
    for j in range(100):
        seg = u[j * 12:(j + 1) * 12]
        t_end = (j + 1) * units.DECISION_S
        tr.add(seg, [t for t in onsets if t_end - units.DECISION_S <= t < t_end], t_end)
    s = tr.scores(period * units.STEP_S)
    assert s["gait_period_s"] == pytest.approx(period * units.STEP_S)
    assert s["nm"] == "1:1" and s["nm_index"] > 0.9 and s["plv"] > 0.9
    assert s["sync"] > 0


def test_sync_tracker_window_keeps_the_latest_steps_in_order():
    tr = SyncTracker(window_s=1.0)
    for j in range(20):
        tr.add(np.full((12, 4, 3), float(j)), [], (j + 1) * 0.1)
    w = tr.window()
    assert w.shape == (120, 4, 3)
    assert w[0, 0, 0] == 10.0 and w[-1, 0, 0] == 19.0


def test_the_window_says_in_words_whether_and_how_soon_the_robot_fell_into_step():
    from app.session import lock_text

    assert lock_text({"locked_since_s": None}) == "not locked"
    assert lock_text({"locked_since_s": 3.2, "lock_nm": "1:1", "lock_after_beats": 0.96}) == "locked 1:1 after 1 beat"
    assert lock_text({"locked_since_s": 12.0, "lock_nm": "2:1", "lock_after_beats": 3.4}) == "locked 2:1 after 3 beats"
