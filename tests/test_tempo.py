"""The tempo map (corob.sim.tempo): grids, the lock measure on known signals, and real embodied runs."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from corob import presets, units
from corob.model.stimulus import impulse_train
from corob.sim import tempo
from corob.sim.evaluate import evaluate_filter


def test_the_two_ranges_are_the_issues_grids():
    r = tempo.ratio_tempos(0.233)
    assert len(r) == 19 and r[0].value == pytest.approx(0.5) and r[-1].value == pytest.approx(2.0)
    assert np.allclose(np.diff(np.log([t.value for t in r])), np.log(4) / 18)  # log-spaced
    assert all(t.period_steps == units.period_steps(t.value * 0.233) for t in r)
    b = tempo.bpm_tempos()
    assert [t.value for t in b] == list(range(60, 201, 10))
    assert b[6].period_s == pytest.approx(0.5)  # 120 BPM
    assert tempo.parse_ratio_range("0.5:2.0:19") == (0.5, 2.0, 19)
    assert tempo.parse_bpm_range("60:200:5") == (60, 200, 5)
    with pytest.raises(ValueError, match="--ratios must be LOW:HIGH:COUNT"):
        tempo.parse_ratio_range("0.5-2")
    with pytest.raises(ValueError, match="--bpm needs"):
        tempo.parse_bpm_range("200:60:5")


def _gait(period_steps_of_step, n_steps):
    """u (steps, 4, 3) of a trot whose k-th cycle lasts period_steps_of_step(k) steps (A neurons only)."""
    phase = np.zeros(n_steps)
    k, t = 0, 0.0
    for i in range(n_steps):
        phase[i] = k + t
        t += 1.0 / period_steps_of_step(k)
        if t >= 1.0:
            t -= 1.0
            k += 1
    u = np.zeros((n_steps, 4, 3))
    for limb, off in enumerate((0.0, 0.5, 0.5, 0.0)):
        u[:, limb, 0] = np.sin(2 * np.pi * (phase + off))
        u[:, limb, 1] = np.cos(2 * np.pi * (phase + off))
    return u


def test_a_gait_that_settles_onto_the_beat_locks_after_the_beats_it_took():
    n = 4800
    beat = 30  # steps: 0.25 s
    train = impulse_train(beat, n, skip_every=4)
    # 12 cycles at 34 steps, then locked 1:1 at the beat period.
    u = _gait(lambda k: 34 if k < 12 else beat, n)
    lock = tempo.gait_lock(u, train)
    assert (lock.n, lock.m) == (1, 1)
    assert lock.lock_s == pytest.approx(beat * units.STEP_S)
    first = np.flatnonzero(train)[0]
    settled_at = 12 * 34  # steps
    assert lock.beats == pytest.approx((settled_at - first) / beat, abs=1.5)
    # A gait of 2 cycles per 3 beats is 2:3; one that never settles has no lock time.
    two_three = tempo.gait_lock(_gait(lambda k: 45, n), train)
    assert (two_three.n, two_three.m) == (2, 3)
    drift = tempo.gait_lock(_gait(lambda k: 31 + (k % 7) * 0.9, n), train)
    assert (drift.n, drift.m) == (0, 0) and math.isnan(drift.beats)


def test_a_tempo_gives_the_numbers_of_the_filter_evaluation_with_the_same_seeds():
    p = presets.load("cpg-normal-seeded-m4")
    tempos = tempo.ratio_tempos(p.t0_s, 1.0, 1.25, 2)
    tm = tempo.preset_tempo_map(p, tempos=tempos, repeats=1)
    for pt, ratio in zip(tm.points, (1.0, 1.25)):
        one = evaluate_filter(p.cpg, p.filter, p.body, t0_s=p.t0_s, ratios=(ratio,), seed=111, repeats=1)
        assert pt.q == one.q[0] and pt.height == one.height[0]
    assert tm.points[0].locked and tm.points[0].nm == "1:1"  # the default locks at its own period
    assert tm.coverage("ratio") == np.mean([pt.locked for pt in tm.points]) and tm.coverage("bpm") is None


def test_the_command_prints_the_map_and_draws_it(tmp_path):
    png = tmp_path / "map.png"
    out = subprocess.run([sys.executable, "-m", "app.cli", "tempo-map", "--preset", "cpg-normal-seeded-m4",
                          "--ratios", "1:1:1", "--bpm", "120:120:10", "--repeats", "1", "--json", "--plot", str(png)],
                         capture_output=True, text=True, check=True)
    doc = json.loads(out.stdout)
    assert set(doc["coverage"]) == {"ratio", "bpm"} and len(doc["points"]) == 2
    assert png.stat().st_size > 10_000
    bad = subprocess.run([sys.executable, "-m", "app.cli", "tempo-map", "--preset", "cpg-normal-seeded-m4",
                          "--bpm", "fast"], capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--bpm must be LOW:HIGH:STEP" in bad.stderr


def test_the_person_column_plays_each_tempo_as_a_person_does_beside_the_same_robot_deaf():
    from corob import presets

    p = presets.load(presets.default_name())
    tm = tempo.preset_tempo_map(p, tempos=tempo.bpm_tempos(110, 120, 10), repeats=1, person=True)
    for pt in tm.points:
        assert pt.person_locked and pt.person_lock_beats is not None and pt.person_lock_beats < 8
        assert pt.person_deaf_locked is False  # deaf, it does not hold a person's wandering beat
    assert tm.person_coverage() == 1.0 and tm.person_coverage(deaf=True) == 0.0
    rec = tempo.coverage_record(tm)
    assert rec["coverage"]["person"] == 1.0 and all("person_locked" in t for t in rec["tempos"])
    plain = tempo.preset_tempo_map(p, tempos=tempo.bpm_tempos(110, 110, 10), repeats=1)
    assert plain.points[0].person_locked is None and "person" not in tempo.coverage_record(plain)["coverage"]
