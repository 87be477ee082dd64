"""The adaptive time scale (corob.model.adaptive): its settings, its choice of lock, and the real robot under beats."""

from __future__ import annotations

import json

import numpy as np
import pytest

from corob import presets, units
from corob.model.adaptive import AdaptiveTimeScale, BeatPeriod, TimeScaleAdapter, lock_period_s
from corob.sim import tempo
from corob.sim.body import Body
from corob.sim.evaluate import sigma0, stimulated_run


def test_bad_settings_are_named_in_one_line():
    with pytest.raises(ValueError, match="adaptive gain must be in"):
        AdaptiveTimeScale(gain=0)
    with pytest.raises(ValueError, match="min_scale <= 1 <= max_scale"):
        AdaptiveTimeScale(min_scale=1.2)
    with pytest.raises(ValueError, match="unknown adaptive setting 'gian'; valid: .*gain"):
        AdaptiveTimeScale.from_json({"gian": 0.3})
    with pytest.raises(ValueError, match="prefer must be one of the multiples"):
        AdaptiveTimeScale(multiples=[1, 4])
    s = AdaptiveTimeScale(base_period_s=0.25)
    assert AdaptiveTimeScale.from_json(json.loads(json.dumps(s.to_json()))) == s


def test_the_lock_is_a_footfall_on_the_beat_within_what_the_body_walks():
    s = AdaptiveTimeScale()
    t0 = 0.25
    assert lock_period_s(0.9 * t0, t0, s) == pytest.approx(0.9 * t0)  # 1:1 at c = 0.9
    assert lock_period_s(0.5 * t0, t0, s) == pytest.approx(t0)  # too fast for 1:1: one gait cycle per 2 beats
    assert lock_period_s(2.0 * t0, t0, s) == pytest.approx(2.0 * t0)  # slow: still a step a beat, at c = 2
    assert lock_period_s(3.0 * t0, t0, s) == pytest.approx(1.5 * t0)  # beyond the body's 2.5: two cycles a beat
    assert lock_period_s(4.0 * t0, t0, s) == pytest.approx(2.0 * t0)  # 60 BPM on a fast trot: c = 2
    assert lock_period_s(12.0 * t0, t0, s) == pytest.approx(s.max_scale * t0)  # beyond the body: its bound


def test_the_adapter_hears_the_beat_through_skips_and_retunes_to_it():
    t0, beat = 0.25, 0.2  # s
    s = AdaptiveTimeScale(base_period_s=t0)
    a = TimeScaleAdapter(s)
    n = int(20 / units.STEP_S)
    train = np.zeros(n)
    idx = np.arange(0, n, round(beat / units.STEP_S))
    train[idx] = 1.0
    train[idx[::4]] = 0.0  # every 4th beat skipped
    phase = 0.0
    for k in range(0, n, units.STEPS_PER_DECISION):
        u = np.zeros((units.STEPS_PER_DECISION, 12, 1))
        for j in range(units.STEPS_PER_DECISION):
            # A CPG whose period is c x t0: the adapter's own c sets it, as in the robot.
            phase += units.STEP_S / (a.scale * t0)
            u[j, 0, 0] = np.sin(2 * np.pi * phase)
        a.update(u, train[k:k + units.STEPS_PER_DECISION])
    assert a.beat_period_s == pytest.approx(beat, abs=units.STEP_S)
    assert a.lock_s == pytest.approx(a.beat_period_s)
    assert a.scale == pytest.approx(a.beat_period_s / t0, rel=0.03)
    assert a.beats_active
    a.update(np.zeros((int(1.0 / units.STEP_S), 12, 1)))  # a second without beats
    assert not a.beats_active


def test_when_the_beats_stop_the_adapter_keeps_the_lock_periods_own_scale():
    """Under the beats a feedback factor makes up for the filter's pull on the CPG; the pull goes with the beats,
    so once they stop c is the lock period's own scale P / T0 (the gait walks on at the beat's tempo)."""
    t0, beat = 0.25, 0.2  # s
    a = TimeScaleAdapter(AdaptiveTimeScale(base_period_s=t0))
    spd = units.STEPS_PER_DECISION
    period = round(beat / units.STEP_S)
    phase, k = 0.0, 0
    for _ in range(int(12 / units.DECISION_S)):
        u = np.zeros((spd, 12, 1))
        stim = np.zeros(spd)
        for j in range(spd):
            # A CPG pulled 6 % slower than c x t0 while it hears beats (a filter's pull), free without them.
            pulled = 1.06 if k * units.STEP_S < 8.0 else 1.0
            phase += units.STEP_S / (a.scale * t0 * pulled)
            u[j, 0, 0] = np.sin(2 * np.pi * phase)
            stim[j] = 1.0 if k * units.STEP_S < 8.0 and k % period == 0 else 0.0
            k += 1
        c = a.update(u, stim)
        if k * units.STEP_S < 8.0:
            under_beats = c
    assert under_beats == pytest.approx(a.lock_s / t0 / 1.06, rel=0.03)  # the feedback answered the pull
    assert not a.beats_active
    assert c == pytest.approx(a.lock_s / t0, rel=1e-12)  # and is dropped with it


@pytest.fixture(scope="module")
def default():
    """The default preset's CPG and filter, played with its filter alone (the tests add the adaptive mode)."""
    return presets.load("cpg-normal-seeded-m1")


def test_the_adaptive_robot_locks_where_the_filter_alone_does_not(default):
    p = default
    b = Body(p.body)
    steps = units.period_steps(0.857 * p.t0_s)
    s0 = sigma0(p.cpg, p.filter)
    alone, _, _ = stimulated_run(p.cpg, p.filter, b, steps, 0.857, p.t0_s, s0, seed=111)
    ad = AdaptiveTimeScale(base_period_s=p.t0_s)
    run, r, train = stimulated_run(p.cpg, p.filter, b, steps, 0.857, p.t0_s, s0, seed=111, adaptive=ad)
    assert alone.q < 0.5 <= 0.9 <= run.q and run.height > 0.75
    assert r.time_scale[-1] == pytest.approx(units.steps_to_s(steps) / p.t0_s, rel=0.1)
    lock = tempo.gait_lock(r.u, train)
    assert (lock.n, lock.m) == (1, 1)


def test_after_the_beats_the_fixed_cpg_returns_and_the_adaptive_one_keeps_the_tempo(default):
    p = default
    fixed = tempo.after_the_beats(p.cpg, p.filter, p.body, t0_s=p.t0_s, ratio=1.25)
    assert fixed.returns_to_own and not fixed.keeps_tempo
    ad = AdaptiveTimeScale(base_period_s=p.t0_s)
    kept = tempo.after_the_beats(p.cpg, p.filter, p.body, t0_s=p.t0_s, ratio=1.25,
                                 adaptive=ad)
    assert kept.keeps_tempo and abs(kept.lock_s - kept.beat_s) <= 0.05 * kept.beat_s
    assert len(set(kept.time_scale)) == 1  # c is held once the beats are gone


def test_a_preset_records_its_play_mode_and_every_runner_applies_it(tmp_path, monkeypatch, default):
    doc = default.to_json()
    doc.update(name="ADAPTIVE-1", play={"adaptive": AdaptiveTimeScale(base_period_s=default.t0_s).to_json()})
    (tmp_path / "ADAPTIVE-1.json").write_text(json.dumps(doc))
    monkeypatch.setenv("COROB_PRESETS", str(tmp_path))
    p = presets.load("ADAPTIVE-1")
    assert p.adaptive == AdaptiveTimeScale(base_period_s=default.t0_s)
    assert p.robot().adaptive == p.adaptive and default.robot().adaptive is None
    import argparse

    from app.play import _robot_spec

    spec = _robot_spec(argparse.Namespace(preset="ADAPTIVE-1", genome=None, filter=None, body=None))
    assert spec[0][0] == "ADAPTIVE-1" and spec[0][5] == p.adaptive
    bad = {**doc, "name": "ADAPTIVE-2", "play": {"adaptive": {"gain": 7}}}
    (tmp_path / "ADAPTIVE-2.json").write_text(json.dumps(bad))
    with pytest.raises(ValueError, match="adaptive gain must be in"):
        presets.load("ADAPTIVE-2").adaptive


def test_evaluate_preset_runs_the_robot_as_the_preset_plays_it(tmp_path, default):
    import subprocess
    import sys

    doc = default.to_json()
    doc.update(name="ADAPTIVE-3", play={"adaptive": AdaptiveTimeScale(base_period_s=default.t0_s).to_json()})
    (tmp_path / "ADAPTIVE-3.json").write_text(json.dumps(doc))
    q = {}
    for name in ("ADAPTIVE-3", default.name):
        out = subprocess.run([sys.executable, "-m", "app.cli", "evaluate", "--preset", name, "--ratios", "0.857",
                              "--repeats", "1", "--json"], capture_output=True, text=True, check=True,
                             env={**__import__("os").environ, "COROB_PRESETS": str(tmp_path)})
        q[name] = json.loads(out.stdout)["filter"]["Q"][0]
    assert q["ADAPTIVE-3"] >= 0.9 > 0.5 > q[default.name]


def test_a_tempo_step_is_taken_up_two_beats_after_it_and_a_persons_scatter_is_not_taken_for_one():
    period = BeatPeriod._beat_period
    iv = [0.6] * 10
    assert period(iv, 0.6) == pytest.approx(0.6)
    iv += [0.375]
    assert period(iv, 0.6) == pytest.approx(0.6)  # one short interval: a misplaced beat, perhaps
    iv += [0.375]
    assert period(iv, 0.6) == pytest.approx(0.375) and iv == [0.375, 0.375]  # two: the new tempo
    rng = np.random.default_rng(3)
    beats = np.cumsum(0.5 + 0.5 * 0.05 * rng.standard_normal(40))  # 5 % jitter
    iv, p = [], None
    for d in np.diff(beats):
        iv.append(float(d))
        p = period(iv, p)
    assert p == pytest.approx(0.5, rel=0.04) and len(iv) == 39  # never reset by the scatter


def test_a_multiple_at_the_edge_of_the_scale_is_not_walked_and_the_one_walked_keeps_its_head_start():
    t0 = 0.2333
    s = AdaptiveTimeScale(base_period_s=t0)
    # 103 bpm: 1:1 asks for c = 2.49 of 2.5, with no room for the feedback: two steps a beat instead.
    assert lock_period_s(60 / 103, t0, s) == pytest.approx(60 / 103 / 2)
    border = 0.535  # about where 1:1 and 2:1 cost the same for this preset
    a = lock_period_s(border, t0, s, keep=border / 2)
    b = lock_period_s(border, t0, s, keep=border)
    assert a == pytest.approx(border / 2) and b == pytest.approx(border)
