"""The MuJoCo quadruped (corob.sim.body): what it is, how it stands, and which way is which."""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from corob import units
from corob.model.genome import CPGGenome
from corob.sim import body as B

# A paper genome (docs/model.md §2.1's example followed by mid-range body alleles).
GENOME = [3, 9, 4, 1, 7, 7, 4, 4, 10, 10, 3, 10, 1, 1, 8, 2, 1, 10, 2, 10, 10, 9, 5, 5, 5, 5, 5, 5, 5, 8, 9, 4]


@pytest.fixture(scope="module")
def normal():
    return B.Body("normal")


@pytest.fixture(scope="module")
def short():
    return B.Body("short")


@pytest.fixture(scope="module", params=["normal", "short"])
def any_body(request, normal, short):
    return {"normal": normal, "short": short}[request.param]


def rad(units_value):
    return units.action_to_rad(units_value)


def quat_about(axis, angle):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])


def place_base(body, quat, z=1.0):
    """Put the base at height z with orientation quat (w, x, y, z), then recompute kinematics."""
    body.reset()
    r = body.root_qpos_adr
    body.data.qpos[r : r + 3] = (0, 0, z)
    body.data.qpos[r + 3 : r + 7] = quat
    mujoco.mj_forward(body.model, body.data)


# --------------------------------------------------------------------------------------
# The morphologies


def test_normal_body_has_solo12_masses(normal):
    m = normal.model
    assert m.body_mass.sum() == pytest.approx(2.508, abs=1e-9)
    assert m.body("base").mass[0] == pytest.approx(1.2)
    for limb in B.LIMBS:
        assert m.body(f"{limb}_shoulder").mass[0] == pytest.approx(0.145)
        assert m.body(f"{limb}_upper").mass[0] == pytest.approx(0.148)
        assert m.body(f"{limb}_lower").mass[0] == pytest.approx(0.027 + 0.007)  # shank + foot
    assert normal.morphology.total_mass_kg == pytest.approx(m.body_mass.sum())


def _segment_lengths(body):
    m = body.model
    upper = np.array([np.linalg.norm(m.body(f"{l}_lower").pos[[0, 2]]) for l in B.LIMBS])
    lower = np.array([np.linalg.norm(m.geom(f"{l}_foot").pos[[0, 2]]) for l in B.LIMBS])
    return upper, lower


def test_segment_lengths_and_joint_placement_follow_solo12(normal):
    upper, lower = _segment_lengths(normal)
    np.testing.assert_allclose(upper, 0.160)
    np.testing.assert_allclose(lower, 0.160)
    m = normal.model
    lf = m.body("LF_shoulder").pos
    np.testing.assert_allclose(lf, [0.2141, 0.0875, 0.0])
    np.testing.assert_allclose(m.body("RH_shoulder").pos, [-0.2141, -0.0875, 0.0])
    # HFE 0.014 m further out than the HAA (and 0.0195 m nearer the centre along x).
    np.testing.assert_allclose(m.body("LF_upper").pos, [-0.0195, 0.014, 0.0])


def test_short_legs_are_40_and_33_percent_shorter(normal, short):
    up_n, low_n = _segment_lengths(normal)
    up_s, low_s = _segment_lengths(short)
    np.testing.assert_allclose(1 - up_s / up_n, 0.40, atol=0.005)
    np.testing.assert_allclose(1 - low_s / low_n, 0.33, atol=0.005)
    assert short.model.body_mass.sum() == pytest.approx(normal.model.body_mass.sum())


def test_joint_ranges_torque_limit_and_actuators(any_body):
    m = any_body.model
    ranges = {"HAA": 0.9, "HFE": 1.45, "KFE": 2.8}
    for joint, lim in ranges.items():
        for limb in B.LIMBS:
            np.testing.assert_allclose(m.joint(f"{limb}_{joint}").range, [-lim, lim])
            act = m.actuator(f"{limb}_{joint}")
            np.testing.assert_allclose(act.forcerange, [-2.7, 2.7])
            np.testing.assert_allclose(act.ctrlrange, [-lim, lim])
    assert m.nu == 12 and m.nv == 18
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_only_primitive_geoms_and_floor_contacts_only(normal):
    m = normal.model
    primitive = {mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CAPSULE,
                 mujoco.mjtGeom.mjGEOM_SPHERE}
    assert {mujoco.mjtGeom(t) for t in m.geom_type} <= primitive
    robot = [g for g in range(m.ngeom) if g != normal.floor_geom_id]
    for g1 in robot:
        for g2 in robot:
            assert not (m.geom_contype[g1] & m.geom_conaffinity[g2])


def test_unknown_morphology_names_the_valid_ones():
    with pytest.raises(ValueError, match="'tall'.*normal, short"):
        B.get_morphology("tall")
    with pytest.raises(ValueError, match="valid names"):
        B.Body("tall")


def test_morphology_errors_name_the_field_and_value():
    with pytest.raises(ValueError, match=r"upper_leg_m must be > 0, got -0\.1"):
        B.Morphology(upper_leg_m=-0.1)
    with pytest.raises(ValueError, match=r"kp_nm_per_rad must be finite, got nan"):
        B.Morphology(kp_nm_per_rad=float("nan"))
    with pytest.raises(ValueError, match=r"base_mass_kg must be a number, got '1'"):
        B.Morphology(base_mass_kg="1")


def test_timestep_must_divide_the_decision_interval():
    assert B.Morphology(timestep_s=0.005).substeps == 20
    assert B.Morphology(timestep_s=0.0025).substeps == 40
    with pytest.raises(ValueError, match=r"timestep_s=0\.007 does not divide the 0\.1 s decision"):
        B.Body("normal", timestep_s=0.007)
    with pytest.raises(ValueError, match=r"timestep_s=0\.15"):
        B.Morphology(timestep_s=0.15)


def test_body_takes_a_timestep_and_a_morphology_object():
    b = B.Body(dataclasses.replace(B.get_morphology("short"), kp_nm_per_rad=12.0), timestep_s=0.0025)
    assert b.model.opt.timestep == 0.0025 and b.substeps == 40
    assert b.model.actuator_gainprm[0, 0] == 12.0
    assert "timestep=\"0.0025\"" in B.build_mjcf(b.morphology)


def test_theta_c_amplitudes():
    assert B.PAPER_THETA_C == 0.015
    assert B.get_morphology("normal").theta_c_amplitude == 0.05
    assert B.get_morphology("short").theta_c_amplitude == 0.05


# --------------------------------------------------------------------------------------
# Kinematics and sign conventions (docs/model.md §11.2 item 4)


def test_numpy_kinematics_match_the_model(any_body):
    rng = np.random.default_rng(3)
    pose = (rng.uniform(-0.5, 0.2, 4), rng.uniform(-1, 1, 4), rng.uniform(-2, 0.5, 4))
    any_body.reset(*pose)
    base = any_body.observe().position
    np.testing.assert_allclose(any_body.foot_positions() - base,
                               B.foot_offsets_m(any_body.morphology, *pose), atol=1e-12)


def test_reset_puts_the_lowest_foot_just_above_the_floor(any_body):
    any_body.reset(*B.nominal_pose(any_body.morphology))
    feet_bottom = any_body.foot_positions()[:, 2] - any_body.morphology.foot_radius_m
    np.testing.assert_allclose(feet_bottom, 0.001, atol=1e-9)
    assert any_body.observe().position[2] == pytest.approx(any_body.height_norm_m + 0.001)
    assert np.all(any_body.data.qvel == 0)
    np.testing.assert_allclose(any_body.data.ctrl[any_body.actuator_ids], np.array(B.nominal_pose(any_body.morphology)))


def test_height_normaliser_is_the_nominal_standing_height():
    assert B.get_morphology("normal").height_norm_m == pytest.approx(0.2794, abs=1e-4)
    assert B.get_morphology("short").height_norm_m == pytest.approx(0.1780, abs=1e-4)
    longer = dataclasses.replace(B.get_morphology("normal"), lower_leg_m=0.2)
    assert longer.height_norm_m > B.get_morphology("normal").height_norm_m


def _hip_positions(body):
    return np.array([body.data.xpos[body.model.body(f"{l}_upper").id] for l in B.LIMBS])


def test_positive_leg_angle_moves_the_foot_backward(normal):
    normal.reset(0.0, 0.0, 0.0)
    straight = normal.foot_positions() - _hip_positions(normal)
    normal.reset(0.0, 0.4, 0.0)
    swung = normal.foot_positions() - _hip_positions(normal)
    np.testing.assert_allclose(straight[:, 0], 0.0, atol=1e-12)
    assert np.all(swung[:, 0] < -0.1)


def test_negative_knee_bends_the_knee_behind_the_hip_foot_line(normal):
    normal.reset(0.0, 0.5, -1.0)
    hip = _hip_positions(normal)
    knee = np.array([normal.data.xpos[normal.model.body(f"{l}_lower").id] for l in B.LIMBS])
    foot = normal.foot_positions()
    # x of the hip-foot line at the knee's height, per limb
    s = (knee[:, 2] - hip[:, 2]) / (foot[:, 2] - hip[:, 2])
    line_x = hip[:, 0] + s * (foot[:, 0] - hip[:, 0])
    assert np.all(knee[:, 0] < line_x - 0.05)


def test_negative_hip_command_splays_both_sides_outward(normal):
    normal.reset(0.0, 0.3, -0.6)
    y0 = normal.foot_positions()[:, 1]
    normal.reset(-0.3, 0.3, -0.6)
    y1 = normal.foot_positions()[:, 1]
    side = np.array([1, -1, 1, -1])  # left limbs have y > 0
    assert np.all(side * (y1 - y0) > 0.05)


def test_left_and_right_legs_are_mirror_images(normal):
    normal.reset(-0.2, 0.4, -0.9)
    feet = normal.foot_positions()
    mirrored = feet[[1, 0, 3, 2]] * [1, -1, 1]
    np.testing.assert_allclose(feet, mirrored, atol=1e-12)


def test_standing_pose_from_a_genome():
    bp = CPGGenome.from_alleles(GENOME).body
    hip, leg, knee = B.standing_pose(bp, theta_c=0.05)
    np.testing.assert_allclose(hip, np.full(4, units.action_to_rad(bp.hip_angle)))
    np.testing.assert_allclose(leg, np.full(4, units.action_to_rad(bp.leg_zero + 0.05)))
    np.testing.assert_allclose(knee, np.full(4, units.action_to_rad(bp.knee_zero)))
    assert hip[0] < 0 and knee[0] < 0 < leg[0]


def test_set_targets_writes_each_actuator_by_name(normal):
    normal.set_targets([0.1, 0.2, 0.3, 0.4], [1.1, 1.2, 1.3, 1.4], -0.5)
    for i, limb in enumerate(B.LIMBS):
        assert normal.data.ctrl[normal.model.actuator(f"{limb}_HAA").id] == pytest.approx(0.1 * (i + 1))
        assert normal.data.ctrl[normal.model.actuator(f"{limb}_HFE").id] == pytest.approx(1.1 + 0.1 * i)
        assert normal.data.ctrl[normal.model.actuator(f"{limb}_KFE").id] == -0.5


# --------------------------------------------------------------------------------------
# Tilt and heading (docs/model.md §2.4, translated from Unity's y-up, z-forward frame)


def test_tilt_helpers_upright():
    top, front = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    assert B.side_tilt(top, front) == 0 and B.front_tilt(front) == 0 and B.tilt_magnitude(top) == 0


def test_right_side_down_is_positive_side_tilt(normal):
    place_base(normal, quat_about([1, 0, 0], 0.3))  # +x roll lowers the right (-y) side
    o = normal.observe()
    left_side = normal.data.xpos[normal.model.body("LF_shoulder").id]
    right_side = normal.data.xpos[normal.model.body("RF_shoulder").id]
    assert right_side[2] < left_side[2]
    assert B.side_tilt(o.top, o.front) == pytest.approx(math.sin(0.3))
    assert B.front_tilt(o.front) == pytest.approx(0.0, abs=1e-12)
    assert B.tilt_magnitude(o.top) == pytest.approx(math.sin(0.3))


def test_nose_down_is_negative_front_tilt(normal):
    place_base(normal, quat_about([0, 1, 0], 0.2))  # +y pitch lowers the nose
    o = normal.observe()
    assert normal.foot_positions()[2, 2] < normal.foot_positions()[0, 2]  # LF below LH
    assert B.front_tilt(o.front) == pytest.approx(-math.sin(0.2))
    assert B.side_tilt(o.top, o.front) == pytest.approx(0.0, abs=1e-12)
    assert B.tilt_magnitude(o.top) == pytest.approx(math.sin(0.2))


def test_tilt_magnitude_matches_the_reference_formula(normal):
    """sqrt(sidetilt^2 + fronttilt^2) (docs/model.md §4) equals |n_top x z| for any orientation."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        place_base(normal, quat_about(rng.normal(size=3), rng.uniform(0, 1.5)))
        o = normal.observe()
        assert math.hypot(B.side_tilt(o.top, o.front), B.front_tilt(o.front)) == pytest.approx(
            B.tilt_magnitude(o.top))


def test_heading_is_the_yaw_of_the_base_x_axis(normal):
    place_base(normal, quat_about([0, 0, 1], 0.7))
    assert normal.heading_rad() == pytest.approx(0.7)
    place_base(normal, quat_about([0, 0, 1], -2.5))
    assert normal.heading_rad() == pytest.approx(-2.5)


# --------------------------------------------------------------------------------------
# Standing and moving


def run_constant(body, seconds):
    """Step with the current targets; per decision: (H, tilt, base xy)."""
    out = []
    for _ in range(int(round(seconds / units.DECISION_S))):
        body.step_decision()
        o = body.observe()
        out.append((body.base_height(), B.tilt_magnitude(o.top), *o.position[:2]))
    return np.array(out)


def test_stands_still_in_the_nominal_pose_for_10_s(any_body):
    any_body.reset(*B.nominal_pose(any_body.morphology))
    trace = run_constant(any_body, 10.0)
    assert any_body.instability() is None
    np.testing.assert_allclose(trace[:, 0], 1.0, atol=0.05)
    assert trace[:, 1].max() < 0.02
    assert np.abs(trace[-1, 2:]).max() < 0.02  # m
    assert any_body.foot_contacts().all()
    assert np.abs(any_body.data.qvel).max() < 1e-3  # at rest, not jittering


@pytest.mark.parametrize("hip,leg,knee", [
    (-0.03, 0.45, -0.64),  # the commonest zero pose among the paper's CPGs
    (-0.03, 0.25, -0.32),
    (-0.03, 0.05, -0.08),  # nearly straight legs
    (-0.27, 0.45, -0.64),  # wide hips
    (-0.09, 0.5, -0.4),  # feet well back: leans 6 degrees nose-down on the normal body
])
def test_paper_zero_poses_stand(any_body, hip, leg, knee):
    any_body.reset(rad(hip), rad(leg), rad(knee))
    trace = run_constant(any_body, 5.0)
    assert any_body.instability() is None
    assert trace[:, 0].min() > 0.75  # "upright" as the paper counts it (docs/model.md §12)
    assert trace[:, 1].max() < 0.15


def test_symmetric_command_gives_mirror_symmetric_motion(normal):
    hip, leg, knee = B.nominal_pose(normal.morphology)
    normal.reset(hip, leg, knee)
    gait = np.array([1, 1, -1, -1])  # front and hind in antiphase, left = right
    worst_joint = worst_y = 0.0
    for k in range(10):
        phase = 2 * math.pi * k * units.DECISION_S / 0.5
        normal.set_targets(hip, leg + 0.3 * math.sin(phase) * gait, knee + 0.3 * math.cos(phase) * gait)
        for _ in range(normal.substeps):
            normal.step()
            q = normal.joint_angles()
            worst_joint = max(worst_joint, np.abs(q[:, [0, 2]] - q[:, [1, 3]]).max())
            worst_y = max(worst_y, abs(normal.data.qpos[normal.root_qpos_adr + 1]))
    assert normal.instability() is None
    assert abs(normal.observe().position[0]) > 0.01  # it did move
    assert worst_joint < 1e-6
    assert worst_y < 1e-6


def _com_ahead_of_feet(body, theta_c):
    hip, leg, knee = B.nominal_pose(body.morphology)
    body.reset(hip, leg, knee)
    body.set_targets(hip, leg + rad(theta_c), knee)
    run_constant(body, 2.0)
    return body.com_xy()[0] - body.foot_positions()[:, 0].mean()


def test_theta_c_moves_the_centre_of_mass_over_the_feet(any_body):
    amp = any_body.morphology.theta_c_amplitude
    back, level, front = (_com_ahead_of_feet(any_body, t) for t in (-amp, 0.0, amp))
    assert back < level - 0.005 and front > level + 0.005  # m
    assert back < 0 < front


def test_foot_contacts(normal):
    normal.reset()
    normal.step(20)
    assert normal.foot_contacts().tolist() == [True] * 4
    normal.reset()
    normal.data.qpos[normal.root_qpos_adr + 2] += 0.1
    mujoco.mj_forward(normal.model, normal.data)
    assert normal.foot_contacts().tolist() == [False] * 4
    # hind feet only: pitch the body nose up about the hind feet
    normal.reset()
    normal.data.qpos[normal.root_qpos_adr + 2] += 0.03
    normal.data.qpos[normal.root_qpos_adr + 3 : normal.root_qpos_adr + 7] = quat_about([0, 1, 0], -0.2)
    mujoco.mj_forward(normal.model, normal.data)
    lowest = normal.foot_positions()[:, 2].min() - normal.morphology.foot_radius_m
    normal.data.qpos[normal.root_qpos_adr + 2] -= lowest + 0.0005
    mujoco.mj_forward(normal.model, normal.data)
    assert normal.foot_contacts().tolist() == [True, True, False, False]


# --------------------------------------------------------------------------------------
# Instability is reported, never raised


def test_a_sound_simulation_reports_no_instability(normal):
    normal.reset()
    normal.step(100)
    assert normal.instability() is None and normal.check_stable() is None


@pytest.fixture
def quiet_log(tmp_path, monkeypatch):
    """MuJoCo appends its warnings to MUJOCO_LOG.TXT in the working directory: keep it out of the repo."""
    monkeypatch.chdir(tmp_path)


def test_nan_in_the_state_is_caught(normal, quiet_log):
    normal.reset()
    normal.data.qvel[7] = np.nan
    assert "non-finite" in normal.instability()
    normal.step(5)  # MuJoCo resets the state itself and only counts a warning
    reason = normal.instability()
    assert reason is not None and "BADQVEL" in reason


def test_absurd_base_velocity_is_caught(normal):
    normal.reset()
    normal.data.qvel[normal.root_dof_adr : normal.root_dof_adr + 3] = (50.0, 0.0, 0.0)
    assert "base speed" in normal.instability()


def test_base_below_floor_or_flown_off_is_caught(normal):
    normal.reset()
    normal.data.qpos[normal.root_qpos_adr + 2] = -0.5
    assert "below the floor" in normal.instability()
    normal.data.qpos[normal.root_qpos_adr + 2] = 5.0
    assert "flown off" in normal.instability()


def test_absurd_gains_blow_up_into_a_reason_not_a_crash(quiet_log):
    wild = dataclasses.replace(B.get_morphology("normal"), kp_nm_per_rad=1e9, kv_nms_per_rad=0.0,
                               torque_limit_nm=1e9, armature_kgm2=0.0)
    b = B.Body(wild)
    reason = None
    for k in range(20):
        b.set_targets(0.0, 0.8 * (-1) ** k, -1.5 * (k % 2))
        b.step_decision()
        reason = b.instability()
        if reason:
            break
    assert reason is not None


def test_instability_survives_an_unreadable_state(normal, monkeypatch):
    monkeypatch.setattr(normal, "data", None)
    assert normal.instability().startswith("state unreadable")


# --------------------------------------------------------------------------------------
# Rendering attaches afterwards


def test_imports_without_any_gl():
    env = dict(os.environ, MUJOCO_GL="disable")
    code = "import corob.sim.body as B; b = B.Body('short'); b.step(10); print(b.instability())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "None"


def test_missing_gl_backend_is_a_clear_runtime_error(normal, monkeypatch):
    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    with pytest.raises(RuntimeError, match=r"MUJOCO_GL=egl.*libegl1.*libosmesa6"):
        B.make_renderer(normal, 64, 48)


def test_renders_from_the_tracking_camera():
    """In a fresh process, since MuJoCo picks its GL backend once, at import."""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL") or "egl")
    code = (
        "import corob.sim.body as B\n"
        "b = B.Body('normal')\n"
        "try:\n"
        "    renderer, render = B.make_renderer(b, 64, 48)\n"
        "except RuntimeError as e:\n"
        "    print('NOGL', e); raise SystemExit\n"
        "frame = render()\n"
        "print(frame.shape, frame.dtype, frame.std() > 5)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    if out.stdout.startswith("NOGL"):
        pytest.skip(out.stdout)
    assert out.stdout.strip() == "(48, 64, 3) uint8 True"
