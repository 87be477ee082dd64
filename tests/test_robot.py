"""The seam between controller and simulation: the CPG side (cpg.Controller) sees only tilts, the body
only targets, and the Robot that composes them is what the evaluation and the session step."""

from __future__ import annotations

import numpy as np
import pytest

from corob import presets
from corob.model import stimulus
from corob.model.cpg import CPG, Controller
from corob.sim.body import Body
from corob.sim.robot import RAMP_FRAMES, Robot


@pytest.fixture(scope="module")
def s34():
    return presets.load("S3-4")


@pytest.fixture(scope="module")
def short():
    return Body("short")


def _train(frames):
    return stimulus.impulse_train(40, 12 * frames, skip_every=4, jitter=0.02, seed=3)


def test_the_controller_alone_reproduces_the_robot_from_the_tilts_it_was_given(s34, short):
    """Nothing but the tilt crosses from the body to the controller: replaying the tilts gives the same targets."""
    frames = 40
    train = _train(frames)
    robot = Robot(s34.cpg, short, s34.filter)
    robot.reset(11)
    tilts, targets, u = [], [], []
    for j in range(frames):
        tilts.append(short.tilt())
        robot.frame(0.5, 0.05, train[12 * j:12 * (j + 1)])
        targets.append(robot.targets_rad[1:].copy())
        u.append(robot.u.copy())
    ctl = Controller(CPG(s34.cpg, s34.filter))
    ctl.reset(11)
    for j, (side, front) in enumerate(tilts):
        ramp = j / RAMP_FRAMES if j < RAMP_FRAMES else 1.0
        new = ctl.decide(side, front, 0.5, 0.05, ramp, train[12 * j:12 * (j + 1)])
        assert np.array_equal(new, targets[j].ravel()) and np.array_equal(ctl.stepper.u, u[j])
    assert np.ptp(np.asarray(targets)[:, 0]) > 0.05  # the legs did move


def test_the_low_pass_trace_comes_from_the_kernel_and_is_the_stimulus_low_pass(s34, short):
    frames = 30
    train = _train(frames)
    robot = Robot(s34.cpg, short, s34.filter)
    robot.reset(5)
    got = []
    for j in range(frames):
        robot.frame(0.5, 0.0, train[12 * j:12 * (j + 1)])
        got.append(robot.lowpass_trace.copy())
        assert robot.lowpass_trace[-1] == robot.lowpass
    want = stimulus.lowpass(train, s34.filter.params.rate)
    np.testing.assert_allclose(np.concatenate(got), want, rtol=1e-12, atol=1e-12)
    assert want.max() > 1.0


def test_without_a_filter_the_low_pass_trace_is_zero(s34, short):
    robot = Robot(s34.cpg, short)
    robot.reset(5)
    robot.frame(0.5, 0.0)
    assert not robot.lowpass_trace.any()


def test_the_body_reads_the_tilt_the_reference_fed_back(short):
    short.reset()
    side, front = short.tilt()
    assert abs(side) < 1e-6 and abs(front) < 1e-6  # level in the nominal pose
    # Roll the base by +0.1 rad about its x axis: the left side up, the right side down, side tilt sin(0.1).
    q = short.data.qpos
    q[3:7] = [np.cos(0.05), np.sin(0.05), 0.0, 0.0]
    import mujoco

    mujoco.mj_kinematics(short.model, short.data)
    side, front = short.tilt()
    assert side == pytest.approx(np.sin(0.1), rel=1e-9) and abs(front) < 1e-12


def test_one_onset_to_step_rule():
    from corob.units import STEP_S

    t = np.array([0.0, STEP_S, 3 * STEP_S, 3 * STEP_S - 1e-6, 12 * STEP_S])
    assert stimulus.onset_steps(t).tolist() == [0, 1, 3, 2, 12]
    assert stimulus.onset_steps(t, start_s=STEP_S).tolist() == [-1, 0, 2, 1, 11]
    train = stimulus.onsets_to_train(t, 13)
    assert np.flatnonzero(train).tolist() == [0, 1, 2, 3, 12]
