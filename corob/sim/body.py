"""The MuJoCo quadruped: a parametric Solo-12-like body (docs/model.md sections 9, 11 and 12).

Build, then compile, then step: :func:`build_mjcf` turns a frozen :class:`Morphology` into an
MJCF string, :class:`Body` compiles it once into ``model`` and ``data``, looks every joint,
actuator and foot up once into index arrays, and steps with a thin ``mj_step``.

Frames and signs (docs/model.md §11.2 items 4 and 5), stated once here:

* World: MuJoCo's right-handed frame, x forward (the robot's initial heading), y left, z up;
  the floor is the plane z = 0.
* Limb order everywhere is the CPG's: 0 = LH, 1 = RH, 2 = LF, 3 = RF.
* Joint angles are radians measured from the straight leg hanging vertically: hip flexion
  (``leg``, HFE) 0 has the thigh vertical, knee 0 has the shank in line with the thigh.
  Both leg joints turn about the body's +y axis on every limb, so a *positive* leg angle
  swings the foot *backward* and a *negative* knee angle bends the knee backward (Solo's
  stance is leg +0.8, knee -1.6 rad).  The left and right legs are mirror images, so the
  same leg and knee command on both sides gives mirror-image motion: corob applies no
  left/right sign flip (the reference's flip, docs/model.md §2.2, existed only because its Unity
  hinges were mirrored).
* Hip abduction (``hip``, HAA) turns about -x on the left legs and +x on the right legs,
  so one command moves both feet outward or both inward; a *negative* command splays
  the feet *outward*.  The genome's hip angle is always negative (-0.03..-0.3 action
  units, up to 27 degrees): read as outward it widens the stance, read as inward it
  would put each foot up to 0.14 m toward the midline and cross the feet under the body.
* One action unit is 90 degrees (:func:`corob.units.action_to_rad`).

Control rate against physics rate: one 0.1 s decision is ``Body.substeps`` physics steps
(checked to be a whole number).  The controller (:class:`corob.sim.robot.Robot`) runs its 12 CPG
steps, then moves the leg and knee targets from the old command to the new one in a few equal
steps across the decision's physics steps, writing those actuators' ``ctrl`` between ``mj_step``
calls (:meth:`Body.set_targets` sets a whole pose at once: reset, tests, benchmarks).
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, fields, replace
from typing import Callable, NamedTuple

import numpy as np

from corob import units
from corob.errors import SetupError, UserError

_GL_HELP = (
    "Rendering on a headless machine needs MUJOCO_GL=egl (with the libegl1 package) or "
    "MUJOCO_GL=osmesa (with libosmesa6)"
)

try:
    import mujoco
except (AttributeError, OSError, RuntimeError) as _e:
    # mujoco loads the GL backend named by MUJOCO_GL at import time, and a missing
    # library surfaces as an obscure error from deep inside PyOpenGL.
    raise ImportError(
        f"importing mujoco failed while loading the MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} "
        f"backend ({type(_e).__name__}: {_e}). {_GL_HELP}; MUJOCO_GL=disable skips GL altogether"
    ) from _e

__all__ = [
    "PAPER_THETA_C",
    "StepRecorder",
    "Footsteps",
    "MIN_AIR_S",
    "touchdowns",
    "LIMBS",
    "Morphology",
    "MORPHOLOGIES",
    "get_morphology",
    "build_mjcf",
    "Body",
    "Observation",
    "standing_pose",
    "nominal_pose",
    "foot_offsets_m",
    "side_tilt",
    "front_tilt",
    "tilt_magnitude",
    "make_renderer",
]

#: The reference's centre-of-mass command amplitude theta_C, in action units (docs/model.md §4, §11.2 item 6).
PAPER_THETA_C: float = 0.015
#: Limb names in CPG order.
LIMBS: tuple[str, ...] = ("LH", "RH", "LF", "RF")
#: +1 for left limbs, -1 for right limbs, in CPG order.
_SIDE = np.array([1.0, -1.0, 1.0, -1.0])
#: +1 for front limbs, -1 for hind limbs, in CPG order.
_FORE = np.array([-1.0, -1.0, 1.0, 1.0])
_JOINTS = ("HAA", "HFE", "KFE")

#: Past this base speed the simulation has blown up rather than the robot having fallen.
MAX_BASE_SPEED_M_S = 20.0
#: A base higher than this has been thrown off the floor by a numerical explosion.
MAX_BASE_HEIGHT_M = 2.0


# --------------------------------------------------------------------------------------
# Morphology


@dataclass(frozen=True)
class Morphology:
    """All numbers that define one body.  Lengths in m, masses in kg, angles in rad.

    Change one with ``dataclasses.replace(morph, upper_leg_m=0.12)``; every derived figure
    (:attr:`height_norm_m`, :attr:`substeps`) is computed from the fields, so it follows.

    The defaults were chosen by running paper CPG genomes on this body through the 30 s
    schedule of docs/model.md §4 (a plain NumPy CPG, 80 normal-body genomes, theta_C amplitude
    0.015 or 0.05); the figures below come from those runs.

    Actuator gains: the real Solo runs joint PD at 1 kHz with kp 5 Nm/rad, kd 0.1 Nms/rad.
    Driven by commands that jump every 0.1 s by up to 0.9 rad, a servo damped that lightly
    (kd/kp = 0.02 s) kept only 4-14% of the genomes upright (H > 0.75) for 30 s.  An
    overdamped servo with kv/kp = 0.1 s, one decision interval, smooths the 10 Hz command
    steps into ramps: kp 10 / 15 / 20 Nm/rad with kv = 0.1 kp kept 75 / 86 / 85% upright
    (44 / 65 / 71% at theta_C 0.05), and kp 15 holds the standing sag to 3%.  The 2.7 Nm
    torque limit still saturates in fast gaits.

    Armature: the reflected rotor inertia of Solo's 9:1 drives is of order 1e-3 kg m^2.
    With the links alone (a few 1e-4 kg m^2) the joints have millisecond modes that a 5 ms
    step resolves badly.  Measured by the per-genome forward displacement of each 10 s
    stage (20 genomes per body), 5 ms with 2e-3 correlates 0.87-0.99 with a 0.5 ms
    reference (0.56-0.94 with 5e-4), while at 0.5 ms 2e-3 and 5e-4 walk alike
    (correlation >= 0.92).

    Timestep: 5 ms (20 steps a decision).  10 ms lowers that correlation to 0.43-0.94;
    2.5 ms raises it to 0.89-1.0 at twice the cost.

    Contact: friction 1.0 (a rubber foot on a hard floor), elliptic cones, MuJoCo's
    default soft contact (about 1 mm penetration when standing).  A standing robot does
    not creep; pushed horizontally with 1/3 of its weight its feet creep by 1 cm/s.  In fast
    gaits the stance feet do scuff: the servos drive them at the friction limit (median
    |F_t|/F_n about 0.4), whatever the cone type or noslip iterations.
    """

    name: str = "normal"
    # Masses (docs/model.md §12).
    base_mass_kg: float = 1.2
    shoulder_mass_kg: float = 0.145
    upper_leg_mass_kg: float = 0.148
    lower_leg_mass_kg: float = 0.027
    foot_mass_kg: float = 0.007
    #: Distance of each shoulder's centre of mass from its HAA axis toward the base centre.
    shoulder_com_inset_m: float = 0.0787
    # Base box, full sizes (Solo-12's collision box).
    base_length_m: float = 0.388
    base_width_m: float = 0.175
    base_height_m: float = 0.05
    # Joint placement (Solo-12, robot_properties_solo): HAA at (+-haa_x, +-haa_y, 0) in the
    # base frame; HFE hfe_inset_x closer to the base centre and hfe_dy further out; the
    # shank and foot sit a further knee_dy and foot_dy outside the thigh.
    haa_x_m: float = 0.2141
    haa_y_m: float = 0.0875
    hfe_inset_x_m: float = 0.0195
    hfe_dy_m: float = 0.014
    knee_dy_m: float = 0.03745
    foot_dy_m: float = 0.008
    # Segments.
    upper_leg_m: float = 0.160
    lower_leg_m: float = 0.160
    upper_leg_radius_m: float = 0.016
    lower_leg_radius_m: float = 0.010
    foot_radius_m: float = 0.016
    # Symmetric joint ranges, +-value.
    hip_range_rad: float = 0.9
    leg_range_rad: float = 1.45
    knee_range_rad: float = 2.8
    # Actuators.
    torque_limit_nm: float = 2.7
    kp_nm_per_rad: float = 15.0
    kv_nms_per_rad: float = 1.5
    #: Reflected rotor inertia per joint (see the class docstring).
    armature_kgm2: float = 2e-3
    # Contact.
    friction: float = 1.0
    # Simulation.
    timestep_s: float = 0.005
    # Controller interface.
    #: Amplitude of the centre-of-mass command theta_C, action units (docs/model.md §11.2 item 6).
    theta_c_amplitude: float = 0.05
    #: The pose that defines H = 1, action units: hip, leg, knee (the leg and knee are a
    #: mid-range genome's zero angles with knee = -2 leg, which puts the foot under the hip).
    nominal_hip_units: float = -0.15
    nominal_leg_units: float = 0.3
    nominal_knee_units: float = -0.6

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise UserError(f"Morphology.name must be a non-empty string, got {self.name!r}")
        non_negative = {"kv_nms_per_rad", "armature_kgm2", "theta_c_amplitude"}
        signed = {"nominal_hip_units", "nominal_leg_units", "nominal_knee_units"}
        for f in fields(self):
            if f.name == "name":
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise UserError(f"Morphology.{f.name} must be a number, got {v!r}")
            if not math.isfinite(v):
                raise UserError(f"Morphology.{f.name} must be finite, got {v!r}")
            if f.name in signed:
                continue
            if f.name in non_negative:
                if v < 0:
                    raise UserError(f"Morphology.{f.name} must be >= 0, got {v!r}")
            elif v <= 0:
                raise UserError(f"Morphology.{f.name} must be > 0, got {v!r}")
        if self.hip_range_rad >= math.pi / 2:
            raise UserError(f"Morphology.hip_range_rad must be < pi/2, got {self.hip_range_rad!r}")
        steps = units.DECISION_S / self.timestep_s
        if steps < 1 - 1e-9 or abs(steps - round(steps)) > 1e-6 * steps:
            raise UserError(
                f"Morphology.timestep_s={self.timestep_s!r} does not divide the {units.DECISION_S} s decision "
                f"interval ({steps:.4g} steps); use {units.DECISION_S}/n, e.g. 0.005 (20 steps)"
            )

    @property
    def substeps(self) -> int:
        """Physics steps per 0.1 s decision."""
        return int(round(units.DECISION_S / self.timestep_s))

    @property
    def total_mass_kg(self) -> float:
        per_leg = self.shoulder_mass_kg + self.upper_leg_mass_kg + self.lower_leg_mass_kg + self.foot_mass_kg
        return self.base_mass_kg + 4 * per_leg

    @property
    def height_norm_m(self) -> float:
        """The height normaliser: base-centre height above the floor in the nominal pose.

        H = base z / height_norm_m, so H = 1 when standing in the nominal pose.  It is a
        fixed figure of the body, computed from the geometry with the lowest foot on the
        floor, not a per-genome one: it is then a physical height comparable across genomes
        and plays the role of the reference's per-body normaliser (0.4 m normal, 0.2 m
        short, docs/model.md §4).  The paper genomes' zero poses stand at H = 0.81 to 1.2, and gravity
        sags the nominal stance to H = 0.97 (mostly hip abduction yielding under load).
        """
        hip, leg, knee = nominal_pose(self)
        return _stance_height_m(self, hip, leg, knee)


MORPHOLOGIES: dict[str, Morphology] = {
    "normal": Morphology(),
    # Paper: 40% shorter upper leg and 33% shorter lower leg, all else equal (docs/model.md §9, 12).
    "short": Morphology(name="short", upper_leg_m=0.096, lower_leg_m=0.107),
}


def get_morphology(name: str) -> Morphology:
    """The registered morphology of that name (see :data:`MORPHOLOGIES`)."""
    try:
        return MORPHOLOGIES[name]
    except (KeyError, TypeError):
        raise UserError(f"unknown morphology {name!r}; valid names: {', '.join(sorted(MORPHOLOGIES))}") from None


def _as_limb_array(x, what: str) -> np.ndarray:
    arr = np.broadcast_to(np.asarray(x, dtype=np.float64), (4,))
    if not np.all(np.isfinite(arr)):
        raise UserError(f"{what} must be finite, got {x!r}")
    return arr


def nominal_pose(morph: Morphology) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The morphology's nominal pose (hip, leg, knee), rad, each shape (4,)."""
    return tuple(
        np.full(4, units.action_to_rad(v))
        for v in (morph.nominal_hip_units, morph.nominal_leg_units, morph.nominal_knee_units)
    )


def standing_pose(body_params, theta_c: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A genome's zero pose (hip, leg, knee), rad, each shape (4,), limbs LH, RH, LF, RF.

    ``body_params`` is a :class:`corob.model.genome.BodyParams` (action units); ``theta_c`` is the
    centre-of-mass command in action units, added to the leg angle (docs/model.md §2.2).  The hip
    angle is the same number on all four limbs: the joint axes do the mirroring.
    """
    hip = np.full(4, units.action_to_rad(body_params.hip_angle))
    leg = np.full(4, units.action_to_rad(body_params.leg_zero + theta_c))
    knee = np.full(4, units.action_to_rad(body_params.knee_zero))
    return hip, leg, knee


def _rot_x(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _rot_y(a: np.ndarray) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    z, o = np.zeros_like(a), np.ones_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def foot_offsets_m(morph: Morphology, hip_rad, leg_rad, knee_rad) -> np.ndarray:
    """Foot-sphere centres in the base frame for a pose, shape (4, 3), m; the model's kinematics in NumPy."""
    hip, leg, knee = (_as_limb_array(v, n) for v, n in ((hip_rad, "hip"), (leg_rad, "leg"), (knee_rad, "knee")))
    zero = np.zeros(4)
    haa = np.stack([_FORE * morph.haa_x_m, _SIDE * morph.haa_y_m, zero], -1)
    hfe = np.stack([-_FORE * morph.hfe_inset_x_m, _SIDE * morph.hfe_dy_m, zero], -1)
    thigh = np.stack([zero, _SIDE * morph.knee_dy_m, np.full(4, -morph.upper_leg_m)], -1)
    shank = np.stack([zero, _SIDE * morph.foot_dy_m, np.full(4, -morph.lower_leg_m)], -1)
    in_shoulder = (
        hfe
        + np.einsum("lij,lj->li", _rot_y(leg), thigh)
        + np.einsum("lij,lj->li", _rot_y(leg + knee), shank)
    )
    # Left HAA axis is -x, right is +x: a rotation about +x by -side * hip.
    return haa + np.einsum("lij,lj->li", _rot_x(-_SIDE * hip), in_shoulder)


def _stance_height_m(morph: Morphology, hip, leg, knee) -> float:
    """Base-centre height with the base level and the lowest foot sphere touching z = 0."""
    return float(morph.foot_radius_m - foot_offsets_m(morph, hip, leg, knee)[:, 2].min())


# --------------------------------------------------------------------------------------
# MJCF


def _f(*values: float) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _solver_options(morph: Morphology) -> dict:
    return {
        "timestep": _f(morph.timestep_s),
        # Integrates the actuators' kv damping implicitly, so the stiff servo damping
        # stays stable at a few-millisecond step.
        "integrator": "implicitfast",
        # Elliptic cones: isotropic friction, half the pyramidal cones' soft-contact creep
        # and no slower on this model.
        "cone": "elliptic",
        # Newton takes 2 iterations (median; 6 at the 99th percentile, 9 at most) in
        # walking; the caps only bound the cost of a pathological step.
        "solver": "Newton",
        "iterations": "20",
        "ls_iterations": "10",
    }


def _look_at_xyaxes(direction: np.ndarray) -> str:
    """A camera's ``xyaxes`` that look along ``direction`` with the world z up in the image."""
    d = direction / np.linalg.norm(direction)
    right = np.cross(d, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    return _f(*right, *np.cross(right, d))


def build_mjcf(morph: Morphology, timestep_s: float | None = None) -> str:
    """The MJCF text of a morphology (optionally with a different physics timestep).

    Bodies: ``base`` (free joint ``root``), then per limb in CPG order ``<L>_shoulder``
    (joint ``<L>_HAA``), ``<L>_upper`` (``<L>_HFE``), ``<L>_lower`` (``<L>_KFE``) with the
    foot geom ``<L>_foot``; position actuators ``<L>_HAA``, ... in the order hip x 4,
    leg x 4, knee x 4.  Only robot-floor contacts are generated (no self-collision).
    The keyframe ``nominal`` holds the nominal pose standing on the floor.
    """
    if timestep_s is not None:
        morph = replace(morph, timestep_s=timestep_s)
    m = morph
    root = ET.Element("mujoco", model=f"corob_{m.name}")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    option = ET.SubElement(root, "option", _solver_options(m))
    # One robot is one constraint island: island discovery is pure overhead (7%).
    ET.SubElement(option, "flag", island="disable")
    visual = ET.SubElement(root, "visual")
    ET.SubElement(visual, "global", offwidth="1920", offheight="1080", azimuth="120", elevation="-20")
    ET.SubElement(visual, "quality", shadowsize="4096")
    ET.SubElement(visual, "headlight", ambient=".3 .3 .3", diffuse=".4 .4 .4", specular="0 0 0")

    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient",
                  rgb1=".4 .6 .8", rgb2="0 0 0", width="512", height="512")
    ET.SubElement(asset, "texture", name="checker", type="2d", builtin="checker",
                  rgb1=".2 .3 .4", rgb2=".1 .15 .2", width="512", height="512", mark="edge", markrgb=".8 .8 .8")
    ET.SubElement(asset, "material", name="floor", texture="checker", texrepeat="1 1", texuniform="true",
                  reflectance=".2")
    ET.SubElement(asset, "material", name="base", rgba=".75 .75 .78 1")
    ET.SubElement(asset, "material", name="shoulder", rgba=".25 .25 .28 1")
    ET.SubElement(asset, "material", name="leg", rgba=".85 .55 .2 1")
    ET.SubElement(asset, "material", name="foot", rgba=".1 .1 .1 1")

    default = ET.SubElement(root, "default")
    # Robot geoms collide with the floor only: contype 1 meets the floor's conaffinity 1,
    # and conaffinity 0 keeps robot geoms from colliding with each other.
    ET.SubElement(default, "geom", contype="1", conaffinity="0", condim="3",
                  friction=_f(m.friction, 0.005, 0.0001))
    ET.SubElement(default, "joint", armature=_f(m.armature_kgm2), damping="0")
    ET.SubElement(default, "position", kp=_f(m.kp_nm_per_rad), kv=_f(m.kv_nms_per_rad),
                  forcerange=_f(-m.torque_limit_nm, m.torque_limit_nm))
    vis = ET.SubElement(default, "default", {"class": "visual"})
    ET.SubElement(vis, "geom", contype="0", conaffinity="0", group="1")

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", name="fill", type="directional", pos="0 0 4", dir="-.3 .5 -1",
                  diffuse=".3 .3 .3", specular="0 0 0", castshadow="false")
    ET.SubElement(world, "geom", name="floor", type="plane", size="0 0 0.05", material="floor",
                  contype="0", conaffinity="1", condim="3", friction=_f(m.friction, 0.005, 0.0001))

    straight_z = m.upper_leg_m + m.lower_leg_m + m.foot_radius_m + 0.001
    base = ET.SubElement(world, "body", name="base", pos=_f(0, 0, straight_z))
    ET.SubElement(base, "freejoint", name="root")
    ET.SubElement(base, "geom", name="base", type="box", material="base", mass=_f(m.base_mass_kg),
                  size=_f(m.base_length_m / 2, m.base_width_m / 2, m.base_height_m / 2))
    # The light and the camera follow the robot's centre of mass, so shadows and framing
    # stay right however far it walks.
    ET.SubElement(base, "light", name="spot", mode="trackcom", pos="0 0 2.5", dir="0 0 -1",
                  diffuse=".7 .7 .7", cutoff="60", exponent="1", castshadow="true")
    cam_pos = np.array([0.7, -1.1, 0.25])
    ET.SubElement(base, "camera", name="track", mode="trackcom", pos=_f(*cam_pos),
                  xyaxes=_look_at_xyaxes(-cam_pos), fovy="45")

    for i, limb in enumerate(LIMBS):
        fx, sy = _FORE[i], _SIDE[i]
        shoulder = ET.SubElement(base, "body", name=f"{limb}_shoulder",
                                 pos=_f(fx * m.haa_x_m, sy * m.haa_y_m, 0))
        ET.SubElement(shoulder, "joint", name=f"{limb}_HAA", axis=_f(-sy, 0, 0),
                      range=_f(-m.hip_range_rad, m.hip_range_rad))
        # The shoulder (HAA-to-HFE link with the HFE motor) reaches in toward the base
        # centre and its mass sits there: an explicit inertial, as Solo-12's URDF has it.
        ET.SubElement(shoulder, "inertial", pos=_f(-fx * m.shoulder_com_inset_m, sy * 0.01, 0),
                      mass=_f(m.shoulder_mass_kg), diaginertia="3e-05 0.00041 0.00041")
        hfe = (-fx * m.hfe_inset_x_m, sy * m.hfe_dy_m, 0)
        ET.SubElement(shoulder, "geom", {"class": "visual"}, name=f"{limb}_shoulder", type="capsule",
                      fromto=_f(-fx * 2 * m.shoulder_com_inset_m, *hfe[1:], *hfe), size=_f(0.022),
                      material="shoulder")
        upper = ET.SubElement(shoulder, "body", name=f"{limb}_upper", pos=_f(*hfe))
        ET.SubElement(upper, "joint", name=f"{limb}_HFE", axis="0 1 0", range=_f(-m.leg_range_rad, m.leg_range_rad))
        knee = (0, sy * m.knee_dy_m, -m.upper_leg_m)
        ET.SubElement(upper, "geom", name=f"{limb}_upper", type="capsule", material="leg",
                      fromto=_f(0, 0, 0, *knee), size=_f(m.upper_leg_radius_m), mass=_f(m.upper_leg_mass_kg))
        lower = ET.SubElement(upper, "body", name=f"{limb}_lower", pos=_f(*knee))
        ET.SubElement(lower, "joint", name=f"{limb}_KFE", axis="0 1 0",
                      range=_f(-m.knee_range_rad, m.knee_range_rad))
        foot = (0, sy * m.foot_dy_m, -m.lower_leg_m)
        ET.SubElement(lower, "geom", name=f"{limb}_lower", type="capsule", material="leg",
                      fromto=_f(0, 0, 0, *foot), size=_f(m.lower_leg_radius_m), mass=_f(m.lower_leg_mass_kg))
        ET.SubElement(lower, "geom", name=f"{limb}_foot", type="sphere", material="foot",
                      pos=_f(*foot), size=_f(m.foot_radius_m), mass=_f(m.foot_mass_kg))

    actuator = ET.SubElement(root, "actuator")
    ranges = {"HAA": m.hip_range_rad, "HFE": m.leg_range_rad, "KFE": m.knee_range_rad}
    for joint in _JOINTS:
        for limb in LIMBS:
            # Targets beyond the joint range would only press the joint into its limit.
            ET.SubElement(actuator, "position", name=f"{limb}_{joint}", joint=f"{limb}_{joint}",
                          ctrlrange=_f(-ranges[joint], ranges[joint]))

    hip, leg, knee = nominal_pose(m)
    z = m.height_norm_m
    qpos = [0, 0, z, 1, 0, 0, 0] + [v for i in range(4) for v in (hip[i], leg[i], knee[i])]
    keyframe = ET.SubElement(root, "keyframe")
    ET.SubElement(keyframe, "key", name="nominal", qpos=_f(*qpos), ctrl=_f(*hip, *leg, *knee))

    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


# --------------------------------------------------------------------------------------
# Tilt measures (docs/model.md §2.4 and 4, translated to MuJoCo's frame)
#
# The reference observed Unity's left-handed frame: x lateral (right), y up, z forward, with
# o[3:6] = n_top and o[6:9] = n_front.  In MuJoCo's right-handed frame (x forward, y left,
# z up) the same vectors have x_ref = -y, y_ref = z, z_ref = x.  Hence
#   sidetilt  = o[3]*o[8] - o[5]*o[6] = top_x*front_y - top_y*front_x = (n_top x n_front)_z,
#               the vertical component of the body's left axis: > 0 when the right side is down;
#   fronttilt = o[7] = front_z: < 0 when the nose is down;
#   tilt      = |n_top x z_hat| = sqrt(sidetilt^2 + fronttilt^2) = sqrt(top_x^2 + top_y^2).


def side_tilt(top: np.ndarray, front: np.ndarray) -> float:
    """Side tilt, the vertical component of the body's left axis; > 0 with the right side down.

    ``top`` and ``front`` are the body's z and x axes in the world frame, shape (3,).
    """
    return float(top[0] * front[1] - top[1] * front[0])


def front_tilt(front: np.ndarray) -> float:
    """Front tilt, the vertical component of the body's x axis; < 0 with the nose down."""
    return float(front[2])


def tilt_magnitude(top: np.ndarray) -> float:
    """Tilt |n_top x z_hat|, the sine of the angle between the body's z axis and the vertical."""
    return float(math.hypot(top[0], top[1]))


# --------------------------------------------------------------------------------------
# The compiled body


class Observation(NamedTuple):
    """The base's pose as the reference observed it (docs/model.md §2.4), world frame.

    ``position`` (3,) m, base centre; ``top`` (3,) the base's z axis; ``front`` (3,) the
    base's x axis (unit vectors).
    """

    position: np.ndarray
    top: np.ndarray
    front: np.ndarray


class Body:
    """A compiled quadruped: ``model``, ``data`` and index arrays into them.

    Index arrays (int, limbs in CPG order LH, RH, LF, RF):
    ``qpos_adr`` and ``dof_adr`` shape (3, 4), rows hip, leg, knee; ``actuator_ids`` (3, 4);
    ``foot_geom_ids`` (4,); ``base_body_id``, ``floor_geom_id``, ``root_qpos_adr``,
    ``root_dof_adr`` (ints).

    Kinematic read-outs (:meth:`observe`, :meth:`foot_positions`, :meth:`com_xy`,
    :meth:`foot_contacts`) reflect the state at the start of the last physics step, as
    ``mj_step`` leaves them: at most one timestep stale.
    """

    def __init__(self, morphology: Morphology | str = "normal", timestep_s: float | None = None):
        if isinstance(morphology, str):
            morphology = get_morphology(morphology)
        elif not isinstance(morphology, Morphology):
            raise TypeError(f"morphology must be a Morphology or a name, got {morphology!r}")
        if timestep_s is not None:
            morphology = replace(morphology, timestep_s=timestep_s)
        self.morphology = morphology
        self.xml = build_mjcf(morphology)
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.substeps = morphology.substeps
        self.timestep_s = float(self.model.opt.timestep)
        self.height_norm_m = morphology.height_norm_m
        self._lookup()
        self.reset()

    def _lookup(self) -> None:
        m = self.model
        obj = mujoco.mjtObj
        jids = np.array([[m.joint(f"{l}_{j}").id for l in LIMBS] for j in _JOINTS])
        self.qpos_adr = m.jnt_qposadr[jids].copy()
        self.dof_adr = m.jnt_dofadr[jids].copy()
        self.actuator_ids = np.array(
            [[mujoco.mj_name2id(m, obj.mjOBJ_ACTUATOR, f"{l}_{j}") for l in LIMBS] for j in _JOINTS]
        )
        self.foot_geom_ids = np.array([mujoco.mj_name2id(m, obj.mjOBJ_GEOM, f"{l}_foot") for l in LIMBS])
        self.base_body_id = mujoco.mj_name2id(m, obj.mjOBJ_BODY, "base")
        self.floor_geom_id = mujoco.mj_name2id(m, obj.mjOBJ_GEOM, "floor")
        root = m.joint("root").id
        self.root_qpos_adr = int(m.jnt_qposadr[root])
        self.root_dof_adr = int(m.jnt_dofadr[root])
        if (self.actuator_ids < 0).any() or (self.foot_geom_ids < 0).any():
            raise RuntimeError("corob.sim.body: the built model lacks an actuator or foot geom (a builder bug)")
        self._hip_act, self._leg_act, self._knee_act = self.actuator_ids
        self._foot_rank = np.full(m.ngeom, -1)
        self._foot_rank[self.foot_geom_ids] = np.arange(4)

    # -- state ----------------------------------------------------------------------

    def reset(self, hip_rad=None, leg_rad=None, knee_rad=None, margin_m: float = 0.001) -> None:
        """Put the robot in a pose, base level at the origin facing +x, at rest.

        Angles in rad, arrays of 4 (CPG order) or scalars; ``None`` takes the nominal pose.
        The base height puts the lowest foot sphere ``margin_m`` above the floor.  The joint
        targets are set to the pose.  Clears MuJoCo's warning counters.
        """
        nominal = nominal_pose(self.morphology)
        pose = [nominal[k] if v is None else _as_limb_array(v, n)
                for k, (v, n) in enumerate(((hip_rad, "hip_rad"), (leg_rad, "leg_rad"), (knee_rad, "knee_rad")))]
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        r = self.root_qpos_adr
        d.qpos[r : r + 7] = (0, 0, 0, 1, 0, 0, 0)
        for row in range(3):
            d.qpos[self.qpos_adr[row]] = pose[row]
        mujoco.mj_kinematics(m, d)
        lowest = (d.geom_xpos[self.foot_geom_ids, 2] - m.geom_size[self.foot_geom_ids, 0]).min()
        d.qpos[r + 2] = margin_m - lowest
        self.set_targets(*pose)
        mujoco.mj_forward(m, d)

    def set_targets(self, hip_rad, leg_rad, knee_rad) -> None:
        """Joint targets, rad, each shape (4,) or a scalar (clamped to the joint ranges by MuJoCo)."""
        ctrl = self.data.ctrl
        ctrl[self._hip_act] = hip_rad
        ctrl[self._leg_act] = leg_rad
        ctrl[self._knee_act] = knee_rad

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps with the current targets."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def step_decision(self) -> None:
        """Advance one 0.1 s decision (``substeps`` physics steps)."""
        mujoco.mj_step(self.model, self.data, nstep=self.substeps)

    def step_decision_ramped(self, actuator_ids, prev, new, chunks: int, *, observer=None,
                             observe_every: int | None = None, frame: int = 0) -> None:
        """Advance one decision while the targets of ``actuator_ids`` move from ``prev`` to ``new``
        in ``chunks`` equal steps, each held for ``substeps / chunks`` physics steps (corob's target
        ramp, docs/model.md §11.2: a target that jumps drives the stiff servo into impacts).

        ``observer(body, frame)``, if given, runs every ``observe_every`` physics steps (default:
        once, at the decision's end).
        """
        ctrl = self.data.ctrl
        m, d = self.model, self.data
        delta = new - prev
        chunk = self.substeps // chunks
        if observer is None:
            for c in range(1, chunks + 1):
                ctrl[actuator_ids] = prev + (c / chunks) * delta
                mujoco.mj_step(m, d, nstep=chunk)
            return
        every = observe_every or self.substeps
        for c in range(1, chunks + 1):
            ctrl[actuator_ids] = prev + (c / chunks) * delta
            for k in range(chunk):
                mujoco.mj_step(m, d)
                if ((c - 1) * chunk + k + 1) % every == 0:
                    observer(self, frame)

    # -- read-outs ------------------------------------------------------------------

    def observe(self) -> Observation:
        """Base position and top/front normals, world frame (copies)."""
        b = self.base_body_id
        xmat = self.data.xmat[b].reshape(3, 3)
        return Observation(self.data.xpos[b].copy(), xmat[:, 2].copy(), xmat[:, 0].copy())

    def joint_angles(self) -> np.ndarray:
        """Joint angles, rad, shape (3, 4): rows hip, leg, knee."""
        return self.data.qpos[self.qpos_adr]

    def joint_velocities(self) -> np.ndarray:
        """Joint velocities, rad/s, shape (3, 4): rows hip, leg, knee."""
        return self.data.qvel[self.dof_adr]

    def base_position(self) -> np.ndarray:
        """The base centre in the world frame, m, shape (3,) (a view: copy it to keep it)."""
        return self.data.xpos[self.base_body_id]

    def tilt(self) -> tuple[float, float]:
        """The base's (side, front) tilt, :func:`side_tilt` and :func:`front_tilt` of its z and x axes
        (docs/model.md §2.4): what the CPG's tilt feedback reads at a decision's start."""
        xmat = self.data.xmat[self.base_body_id]
        return side_tilt(xmat[2::3], xmat[0::3]), front_tilt(xmat[0::3])

    def heading_rad(self) -> float:
        """Yaw of the base's x axis in the world xy plane, rad, 0 along +x, positive turning left."""
        xmat = self.data.xmat[self.base_body_id]
        return math.atan2(xmat[3], xmat[0])

    def base_height(self) -> float:
        """Normalised height H = base-centre z / ``height_norm_m`` (1 standing in the nominal pose)."""
        return float(self.data.xpos[self.base_body_id, 2] / self.height_norm_m)

    def com_xy(self) -> np.ndarray:
        """The whole robot's centre of mass in the world xy plane, shape (2,), m."""
        return self.data.subtree_com[self.base_body_id, :2].copy()

    def foot_positions(self) -> np.ndarray:
        """Foot-sphere centres, world frame, shape (4, 3), m."""
        return self.data.geom_xpos[self.foot_geom_ids].copy()

    def foot_contacts(self) -> np.ndarray:
        """Which feet touch the floor, bool shape (4,)."""
        d = self.data
        out = np.zeros(4, dtype=bool)
        if d.ncon:
            pairs = d.contact.geom[: d.ncon]
            other = np.where(pairs[:, 0] == self.floor_geom_id, pairs[:, 1],
                             np.where(pairs[:, 1] == self.floor_geom_id, pairs[:, 0], -1))
            rank = self._foot_rank[other[other >= 0]]
            out[rank[rank >= 0]] = True
        return out

    def instability(self) -> str | None:
        """None while the simulation is sound, else a short reason; never raises.

        Checks NaN/inf in the state, MuJoCo's warnings since the last :meth:`reset`
        (bad qpos/qvel/qacc make MuJoCo reset the state silently, so the counters are the
        only trace), an absurd base speed and a base below the floor or thrown into the air.
        """
        try:
            d = self.data
            if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
                return "non-finite qpos or qvel"
            for warn in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
                         mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADCTRL,
                         mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL):
                if d.warning[warn].number > 0:
                    return f"MuJoCo warning {warn.name} ({d.warning[warn].number}x)"
            v = d.qvel[self.root_dof_adr : self.root_dof_adr + 3]
            speed = float(np.sqrt(v @ v))
            if speed > MAX_BASE_SPEED_M_S:
                return f"base speed {speed:.3g} m/s > {MAX_BASE_SPEED_M_S} m/s"
            z = float(d.qpos[self.root_qpos_adr + 2])
            if z < 0:
                return f"base below the floor (z = {z:.3g} m)"
            if z > MAX_BASE_HEIGHT_M:
                return f"base flown off (z = {z:.3g} m > {MAX_BASE_HEIGHT_M} m)"
            return None
        except Exception as e:  # a diagnostic must not take the caller down with it
            return f"state unreadable ({type(e).__name__}: {e})"

    def check_stable(self) -> str | None:
        """Alias of :meth:`instability`: None when stable, else the reason."""
        return self.instability()


class StepRecorder:
    """An observer for ``Robot.frame(observer=..., observe_every=1)``: the state after every
    physics step of one decision, for a window that plays the decision back smoothly and for
    footsteps placed to the physics step (5 ms), not to the decision (0.1 s).

    After a decision: ``qpos`` (substeps, nq) and ``contacts`` (substeps, 4) bool, limbs in
    CPG order; ``n`` steps recorded.  :meth:`clear` before each decision.
    """

    def __init__(self, body: "Body"):
        self.qpos = np.zeros((body.substeps, body.model.nq))
        self.contacts = np.zeros((body.substeps, 4), dtype=bool)
        self.n = 0

    def clear(self) -> None:
        self.n = 0

    def __call__(self, body: "Body", frame: int) -> None:
        i = self.n
        if i < self.qpos.shape[0]:
            self.qpos[i] = body.data.qpos
            self.contacts[i] = body.foot_contacts()
            self.n = i + 1


#: A foot lands only after this long in the air: a stance foot that chatters (loses the floor
#: for a physics step or two, common in fast gaits) is not a new footstep.
MIN_AIR_S = 0.04


class Footsteps:
    """Footsteps across decisions: a foot that touches the floor after at least ``min_air_s``
    in the air (see :data:`MIN_AIR_S`).  The one rule for what counts as a step, shared by the
    window, the sound and robots that hear each other.

    ``update(contacts)`` takes one decision's contact rows (n, 4) bool (a :class:`StepRecorder`'s)
    and returns ``(step, leg)`` int arrays, ``step`` indexing those rows; ``reset(contacts)``
    restarts from the feet's current contacts (4,).
    """

    def __init__(self, timestep_s: float, min_air_s: float = MIN_AIR_S):
        if not (math.isfinite(timestep_s) and timestep_s > 0):
            raise ValueError(f"timestep_s must be a positive number of seconds, got {timestep_s!r}")
        self.min_air = max(1, int(round(min_air_s / timestep_s)))
        self._air = np.zeros(4, dtype=np.int64)  # physics steps each foot has been in the air

    def reset(self, contacts) -> None:
        self._air[:] = np.where(np.asarray(contacts, dtype=bool), 0, self.min_air)

    def update(self, contacts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(contacts, dtype=bool)
        steps, legs = [], []
        air = self._air
        for k in range(c.shape[0]):
            row = c[k]
            for g in range(4):
                if row[g]:
                    if air[g] >= self.min_air:
                        steps.append(k)
                        legs.append(g)
                    air[g] = 0
                else:
                    air[g] += 1
        return np.asarray(steps, dtype=np.int64), np.asarray(legs, dtype=np.int64)


def touchdowns(contacts: np.ndarray, before: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Foot touchdowns in a run of contact samples: the samples where a foot that was in the
    air touches the floor.

    ``contacts`` (n, 4) bool, one row per physics step; ``before`` (4,) bool, the contacts just
    before the first row.  Returns ``(step, leg)``, int arrays in time order (leg order within
    a step), ``step`` indexing the rows of ``contacts``.
    """
    c = np.asarray(contacts, dtype=bool)
    prev = np.vstack([np.asarray(before, dtype=bool)[None, :], c[:-1]])
    step, leg = np.nonzero(c & ~prev)
    return step, leg


# --------------------------------------------------------------------------------------
# Rendering (attached afterwards; GL is loaded only here)


def make_renderer(body: Body, width: int = 640, height: int = 480,
                  camera: str = "track") -> tuple["mujoco.Renderer", Callable[[], np.ndarray]]:
    """An offscreen renderer for ``body`` and a function returning the current frame.

    The frame is uint8 shape (height, width, 3) from ``camera`` (the tracking camera by
    default).  Raises RuntimeError naming the GL backend to install when none works.
    """
    backend = os.environ.get("MUJOCO_GL", "") or "unset"
    try:
        renderer = mujoco.Renderer(body.model, height=height, width=width)
    except ValueError:  # a size beyond the offscreen buffer: the caller's mistake, said by MuJoCo
        raise
    except Exception as e:
        raise SetupError(f"cannot create a MuJoCo renderer (MUJOCO_GL={backend}): {e}. {_GL_HELP}") from e

    def render() -> np.ndarray:
        renderer.update_scene(body.data, camera=camera)
        return renderer.render()

    return renderer, render
