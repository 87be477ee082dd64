"""corob.sim.duet headless: who hears whom, the latency of a heard footstep, the display scene, the
robots' own voices, and the lock itself (the pair m1/m2 coupled locks from several starting phases
within a stated number of cycles; uncoupled it does not)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from corob import presets, units
from corob.errors import UserError
from corob.media import sonify
from corob.sim import duet
from corob.sim.body import MIN_AIR_S

#: corob duet's default pair: T0 0.233 s and 0.350 s (the issue named m1 and m3 of the runs' generation 178,
#: 0.233 s and 0.333 s; the finished runs' m3 is 0.308 s, m2 0.350 s).
PAIR = ("cpg-normal-seeded-m1", "cpg-normal-seeded-m2")
#: The lock is reached within this many gait cycles (of the faster robot, at the locked period)
#: from every starting phase tried: measured 10-22 over six seed pairs, 30 s runs (the sliding
#: 6 s window that measures it is itself about 17 cycles long).
MAX_CYCLES_TO_LOCK = 40


@pytest.fixture(scope="module")
def pair():
    return [presets.load(n) for n in PAIR]


def test_hearing_all_ring_deaf_and_uncoupled():
    h = duet.hearing(4, duet.Coupling())
    assert h.sum() == 12 and not h.diagonal().any()
    ring = duet.hearing(4, duet.Coupling(topology="ring"))
    assert ring.sum(axis=1).tolist() == [2, 2, 2, 2] and ring[0, 1] and ring[0, 3] and not ring[0, 2]
    deaf = duet.hearing(3, duet.Coupling(deaf=(0,)))
    assert not deaf[0].any() and deaf[1, 0] and deaf[2, 0]
    assert not duet.hearing(3, duet.Coupling(coupled=False)).any()
    with pytest.raises(UserError, match="deaf robot 5"):
        duet.hearing(2, duet.Coupling(deaf=(5,)))


@pytest.mark.parametrize("kw, words", [({"strength": -1}, "strength"), ({"delay_s": math.nan}, "delay_s"),
                                       ({"topology": "star"}, "topology"), ({"feet": "XX"}, "feet")])
def test_bad_coupling_is_one_clear_error(kw, words):
    with pytest.raises(UserError, match=words):
        duet.Coupling(**kw)


def test_adaptive_auto_picks_the_faster_robots():
    assert duet.adaptive_robots([0.233, 0.350]) == (0,)
    # A deaf fast robot hears nobody slower, so it does not adapt (a leader keeps its tempo).
    assert duet.adaptive_robots([0.233, 0.333], hears=duet.hearing(2, duet.Coupling(deaf=(0,)))) == ()
    assert duet.adaptive_robots([0.2, 0.3, 0.25], hears=duet.hearing(3, duet.Coupling())) == (0, 2)
    assert duet.adaptive_robots([0.3, 0.3]) == ()
    assert duet.adaptive_robots([0.2, 0.3], "all") == (0, 1)
    assert duet.adaptive_robots([0.2, 0.3], [1]) == (1,)
    with pytest.raises(UserError):
        duet.adaptive_robots([0.2, 0.3], [2])


def test_a_heard_footstep_is_an_impulse_one_decision_plus_the_delay_later(pair):
    """Every impulse robot A's filter got is robot B's LH landing + 0.1 s + delay, at the CPG step it
    falls in, with the coupling's height; B is deaf and hears nothing."""
    robots, _ = duet.ensemble_robots(pair, "none")
    delay = 0.03
    c = duet.Coupling(strength=0.7, delay_s=delay, deaf=(1,), refractory_s=0.0)
    r = duet.run(robots, 6.0, coupling=c, seeds=[5, 6])
    lh_b = np.array([t for t, leg in r.touchdowns[1] if leg == 0])
    assert lh_b.size >= 10
    heard = lh_b + duet.LATENCY_S + delay
    heard = heard[heard < r.duration_s]
    want = np.zeros(r.stim.shape[1])
    want[np.floor(heard / units.STEP_S + 1e-9).astype(int)] = 0.7
    np.testing.assert_allclose(r.stim[0], want)
    assert not r.stim[1].any()
    # Landings are debounced: no foot lands twice within MIN_AIR_S of the air.
    for i in range(2):
        for leg in range(4):
            t = np.array([s for s, g in r.touchdowns[i] if g == leg])
            assert t.size >= 5 and np.diff(t).min() > MIN_AIR_S


def test_the_pair_locks_from_several_starting_phases_and_not_uncoupled(pair):
    for seeds in ([1, 2], [7, 30], [111, 118]):
        robots, adapting = duet.ensemble_robots(pair)
        assert adapting == (0,)
        r = duet.run(robots, 30.0, seeds=seeds)
        assert r.upright.all()
        s = duet.scores(r.u)
        assert s.nm == "1:1" and s.nm_index >= 0.9, (seeds, s)
        cycles = duet.cycles_to_lock(r.u[0], r.u[1])
        assert cycles <= MAX_CYCLES_TO_LOCK, (seeds, cycles)
        # Locked 1:1: both walk at one period, A slowed from 0.233 s, B nearly its own.
        assert abs(s.periods_s[0] - s.periods_s[1]) < 0.02 and s.periods_s[0] > 0.28
    robots, _ = duet.ensemble_robots(pair)
    free = duet.scores(duet.run(robots, 30.0, coupling=duet.Coupling(coupled=False), seeds=[1, 2]).u)
    assert free.nm_index < 0.6
    assert free.periods_s[0] == pytest.approx(0.233, abs=0.01) and free.periods_s[1] == pytest.approx(0.350, abs=0.01)


def test_the_scene_holds_every_robot_where_it_stands(pair):
    import mujoco

    robots, _ = duet.ensemble_robots(pair, "none")
    ens = duet.Ensemble(robots, record_steps=True)
    ens.reset([1, 2])
    fr = ens.frame(0.5, 0.0)
    scene = duet.Scene([r.body for r in robots], spacing_m=0.7, follow_s=None)
    assert fr.qpos_steps[0].shape == (robots[0].body.substeps, robots[0].body.model.nq)
    scene.set([r.body.data.qpos for r in robots])
    d = scene.data
    for i, r in enumerate(robots):
        own = r.body.data
        mujoco.mj_forward(r.body.model, own)
        shift = np.array([0.0, scene.offsets_y[i], 0.0])
        np.testing.assert_allclose(d.xpos[scene.robot_base_ids[i]], own.xpos[r.body.base_body_id] + shift, atol=1e-9)
        np.testing.assert_allclose(d.geom_xpos[scene.foot_geom_ids[4 * i:4 * i + 4]],
                                   own.geom_xpos[r.body.foot_geom_ids] + shift, atol=1e-9)
    assert abs(scene.offsets_y[0] - scene.offsets_y[1]) == pytest.approx(0.7)
    steps = scene.qpos_steps(fr.qpos_steps)
    assert steps.shape == (robots[0].body.substeps, scene.model.nq)


def test_the_scenes_lanes_keep_walking_robots_in_view(pair):
    """With lanes (the treadmill), each robot is shown near its lane however far it walked; within a
    second its motion is what was simulated, less a steady glide."""
    robots, _ = duet.ensemble_robots(pair, "none")
    ens = duet.Ensemble(robots, record_steps=True)
    ens.reset([1, 2])
    scene = duet.Scene([r.body for r in robots], follow_s=2.0)
    base = [scene.model.jnt_qposadr[scene.model.joint(f"r{i}/root").id] for i in range(2)]
    real, shown = [], []
    for _ in range(100):
        fr = ens.frame(0.5, 0.0)
        q = scene.qpos_steps(fr.qpos_steps)
        real.append([fr.qpos_steps[i][-1][:2] for i in range(2)])
        shown.append([q[-1][b:b + 2] - [0.0, scene.offsets_y[i]] for i, b in enumerate(base)])
    real, shown = np.array(real), np.array(shown)
    walked = np.linalg.norm(real[-1] - real[0], axis=1)
    assert walked.max() > 0.5  # they really walk away
    assert np.abs(shown).max() < 0.5 * walked.max() + 0.1
    # Within a second the motion is the simulated one, less a steady glide (the treadmill's band).
    t = np.arange(10.0)

    def wobble(x):
        return x - np.polyval(np.polyfit(t, x, 1), t)

    for i in range(2):
        for ax in range(2):
            np.testing.assert_allclose(wobble(shown[-10:, i, ax]), wobble(real[-10:, i, ax]), atol=0.01)


def test_each_robot_has_its_own_voice():
    rate = 48_000
    assert sonify.footstep_kind(2) == 2 and sonify.footstep_kind(1, voice=1) == 5
    np.testing.assert_array_equal(sonify.waveform(rate, 0), sonify.footstep(rate, 0))

    def pitch(x):
        spec = np.abs(np.fft.rfft(x, 1 << 16))
        return np.argmax(spec) * rate / (1 << 16)

    p0, p1 = pitch(sonify.waveform(rate, 0)), pitch(sonify.waveform(rate, 4))
    assert p1 / p0 == pytest.approx(sonify.VOICE_PITCH[1], rel=0.05)
    track = sonify.mix([(0.1, 0), (0.3, sonify.footstep_kind(0, voice=1))], 0.5)
    assert np.abs(track[4800:5400]).max() > 0.1 and np.abs(track[14400:15000]).max() > 0.1
    with pytest.raises(ValueError, match="voice"):
        sonify.footstep_kind(0, voice=sonify.VOICES)


def test_a_group_finds_one_beat(pair):
    """m1, m2, m1, m2 on a ring (each m1 hears two slower m2s, so it adapts): every pair locks 1:1.  The
    refractory interval is what makes it work: without it an m1 hears two beats a cycle while the group
    is still out of step, and follows neither."""
    m1, m2 = pair
    group = [m1, m2, m1, m2]
    c = duet.Coupling(topology="ring")
    robots, adapting = duet.ensemble_robots(group, "auto", c)
    assert adapting == (0, 2)
    s = duet.scores(duet.run(robots, 30.0, coupling=c, seeds=[1, 2, 3, 4]).u)
    assert s.nm == "1:1" and s.nm_index >= 0.9, s
    c = duet.Coupling(topology="ring", refractory_s=0.0)
    robots, _ = duet.ensemble_robots(group, "auto", c)
    assert duet.scores(duet.run(robots, 30.0, coupling=c, seeds=[1, 2, 3, 4]).u).nm_index < 0.6
