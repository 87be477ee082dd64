"""The robot: a CPG (and its filter) driving the MuJoCo body, one 0.1 s decision at a time.

One decision (docs/model.md §2.2-2.4), in :meth:`Robot.frame`:

1. the observation at its start gives the tilt feedback into neurons A and B (docs/model.md §2.4);
2. the CPG runs its 12 steps (with the filter and this decision's 12 stimulus samples);
3. the change of h(u_A), h(u_B) over the decision becomes leg and knee targets
   (``2 ramp S0(2 amp (old - new)) + zero``, plus theta_C on the leg; 1 action unit = 90
   degrees; no left/right sign flip, as the body is mirror-symmetric, docs/model.md §11.2 item 4);
4. the targets move from the previous decision's to the new ones in ``interp_chunks`` equal
   steps across the decision's physics steps.

Step 4 is corob's choice: the reference's Unity joints got a new target every 0.1 s. Targets
that jump (up to 0.9 rad at the knee) drive the stiff servo into impacts: on the paper's 38
champions 29 stay upright with jumps, 34 with 4-step ramps (``benchmarks``/tests record it).

The evaluation (:mod:`corob.evaluate`) and the real-time app both step a :class:`Robot`, so
what a user plays with is exactly what was evolved and scored.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
from numba import njit

from corob import units
from corob.body import Body, standing_pose
from corob.cpg import BURN_IN_STEPS, CPG, _run

__all__ = ["Robot", "RAMP_FRAMES", "BURN_IN_STEPS"]

#: Frames of the amplitude ramp at the start of a run (docs/model.md §2.2: ramp = j / 20).
RAMP_FRAMES = 20
_RAD_PER_UNIT = units.RAD_PER_ACTION_UNIT  # frozen into the kernel like cpg._DT
_DT_CU = units.DT_CU
#: Signs of the tilt feedback per limb, CPG order (docs/model.md §2.4): R +1 on the left, F +1 on the hind limbs.
_R = np.array([1.0, -1.0, 1.0, -1.0])
_F = np.array([1.0, 1.0, -1.0, -1.0])


@njit(cache=True, error_model="numpy")
def _decide(xmat, gains, u, v, cp, fu, fv, lp, fp, has_filter, idc, stim, fb, tr_u, tr_out, old_h, amp, zero,
            ramp, theta_c, out_rad, cpg_dt):
    """One decision's controller work: tilt feedback, 12 CPG steps, leg and knee targets.

    ``xmat`` (9,) the base's rotation; ``gains`` (2, 8) side- and front-tilt gains per
    feedback row (4 * neuron + limb); ``old_h`` (8,) h(u_A), h(u_B) at the previous decision's
    end, updated in place; ``amp``/``zero`` (2,) leg and knee amplitude and zero angle;
    ``out_rad`` (8,) receives leg targets then knee targets, rad; ``cpg_dt`` the CPG's Euler step
    (dt / c, :mod:`corob.adaptive`).  Returns (side, front tilt).
    """
    # Body z axis = column 2, x axis = column 0 of the row-major rotation (docs/model.md §2.4 in MuJoCo's frame).
    top_x, top_y = xmat[2], xmat[5]
    front_x, front_y, front_z = xmat[0], xmat[3], xmat[6]
    side = top_x * front_y - top_y * front_x
    front = front_z
    steps = idc.shape[0]
    for n in range(steps):
        for r in range(8):
            fb[n, r, 0] = gains[0, r] * side + gains[1, r] * front
    _run(steps, u, v, cp, fu, fv, lp, fp, has_filter, True, idc, stim, fb, True, tr_u, tr_out, True, cpg_dt)
    for i in range(4):
        for k in range(2):
            h = u[3 * i + k, 0]
            h = h * (h > 0.0)
            delta = old_h[4 * k + i] - h
            old_h[4 * k + i] = h
            x = 2.0 * amp[k] * delta
            s0 = 1.0 / (1.0 + math.exp(-x)) - 0.5
            cmd = 2.0 * ramp * s0 + zero[k] + (theta_c if k == 0 else 0.0)
            out_rad[4 * k + i] = cmd * _RAD_PER_UNIT
    return side, front


class Robot:
    """A CPG genome (and optional filter) driving a compiled :class:`~corob.body.Body`.

    ``Robot(genome, body, filter=None, interp_chunks=4)``; call :meth:`reset` before the first
    :meth:`frame`.  After a frame, ``u`` (12, 1) holds the CPG state in the kernel layout
    (row 3 * limb + neuron), ``filter_u`` (6, 1) the filter's, ``targets_rad`` (3, 4) the
    targets just sent (rows hip, leg, knee), ``lowpass`` the filtered stimulus I_f.
    """

    def __init__(self, genome, body: Body, filter=None, interp_chunks: int = 4, adaptive=None):
        if interp_chunks < 1 or body.substeps % interp_chunks:
            raise ValueError(f"interp_chunks must divide the {body.substeps} physics steps of a decision, "
                             f"got {interp_chunks}")
        self.cpg = CPG(genome, filter)
        self.body = body
        self.interp_chunks = interp_chunks
        bp = self.cpg.genome.body
        self._gains = np.stack([
            np.concatenate([bp.q_a_side * _R, bp.q_b_side * _R]),
            np.concatenate([bp.q_a_front * _F, bp.q_b_front * _F]),
        ])
        self._amp = np.array([bp.leg_amp, bp.knee_amp])
        self._zero = np.array([bp.leg_zero, bp.knee_zero])
        spd = units.STEPS_PER_DECISION
        self._idc = np.empty((spd, 1))
        self._fb = np.zeros((spd, 8, 1))
        self._no_stim = np.zeros((spd, 1))
        self._stim = np.zeros((spd, 1))
        self._tr_u = np.empty((spd, 12, 1))
        self._tr_out = np.zeros((spd, 4, 1))
        self._new = np.empty(8)
        self._lk_ids = np.concatenate([body.actuator_ids[1], body.actuator_ids[2]])
        self._frac = np.arange(1, interp_chunks + 1) / interp_chunks
        self.stepper = None
        self.frame_index = 0
        # corob's adaptive time scale (corob.adaptive), None for the paper's fixed CPG: c on the
        # CPG's time constants, retuned from the beats each decision.
        self.adaptive = adaptive
        self._adapter = None
        self.time_scale = 1.0

    @property
    def has_filter(self) -> bool:
        return self.cpg.filter is not None

    def reset(self, seed: int, filter_seed: int | None = None, *, burn_in_i_dc: float = 1.0,
              theta_c: float = 0.0, burn_in_steps: int = BURN_IN_STEPS) -> None:
        """Seed the CPG (docs/model.md §11.1 item 3), burn it in (filter uncoupled, docs/model.md §11.1 item 5), stand the body in the genome's pose."""
        self.stepper = self.cpg.stepper(self.cpg.initial_state(seed, filter_seed))
        self.stepper.step(burn_in_steps, burn_in_i_dc, coupled=False)
        self.hip_rad, leg, knee = standing_pose(self.cpg.genome.body, theta_c)
        self.body.reset(self.hip_rad, leg, knee)
        st = self.stepper
        self._old_h = np.concatenate([np.maximum(st.u[0::3, 0], 0.0), np.maximum(st.u[1::3, 0], 0.0)])
        self._prev = self.body.data.ctrl[self._lk_ids].copy()
        self.targets_rad = np.stack([self.hip_rad, leg, knee])
        self.frame_index = 0
        self._adapter = None if self.adaptive is None else self.adaptive.adapter()
        self.time_scale = 1.0

    @property
    def u(self) -> np.ndarray:
        return self.stepper.u

    @property
    def filter_u(self) -> np.ndarray:
        return self.stepper.fu

    @property
    def lowpass(self) -> float:
        return float(self.stepper.lp[0])

    def frame(self, i_dc: float, theta_c: float, stimulus=None, *, tr_u=None, tr_out=None, observer=None,
              observe_every: int | None = None) -> float:
        """Run one 0.1 s decision; returns the tilt magnitude observed at its start.

        ``stimulus``: None or the decision's 12 per-step impulse values (shape (12, 1) or (12,)).
        ``tr_u`` (12, 12, 1) and ``tr_out`` (12, 4, 1), if given, receive u and the filter
        output after each CPG step.  ``observer(body, frame)`` runs every ``observe_every``
        physics steps.  The amplitude ramps over the first 20 frames after :meth:`reset`.
        """
        if self.stepper is None:
            raise RuntimeError("call Robot.reset(seed) before the first frame")
        st = self.stepper
        body = self.body
        d = body.data
        j = self.frame_index
        ramp = j / RAMP_FRAMES if j < RAMP_FRAMES else 1.0
        self._idc.fill(i_dc)
        if stimulus is None:
            s = self._no_stim
        else:
            s = self._stim
            s[:, 0] = np.ravel(stimulus)
        trace = self._tr_u if tr_u is None else tr_u
        side, front = _decide(d.xmat[body.base_body_id], self._gains, st.u, st.v, st.cp, st.fu, st.fv, st.lp, st.fp,
                              st.has_filter, self._idc, s, self._fb, trace,
                              self._tr_out if tr_out is None else tr_out, self._old_h, self._amp, self._zero, ramp,
                              float(theta_c), self._new, _DT_CU / self.time_scale)
        if self._adapter is not None:
            self.time_scale = self._adapter.update(trace, None if stimulus is None else s)
        new = self._new
        prev = self._prev
        delta = new - prev
        ctrl = d.ctrl
        m = body.model
        chunk = body.substeps // self.interp_chunks
        if observer is None:
            for c in range(self.interp_chunks):
                ctrl[self._lk_ids] = prev + self._frac[c] * delta
                mujoco.mj_step(m, d, nstep=chunk)
        else:
            every = observe_every or body.substeps
            for c in range(self.interp_chunks):
                ctrl[self._lk_ids] = prev + self._frac[c] * delta
                for k in range(chunk):
                    mujoco.mj_step(m, d)
                    if (c * chunk + k + 1) % every == 0:
                        observer(body, j)
        self._prev = new.copy()
        self.targets_rad[1] = new[:4]
        self.targets_rad[2] = new[4:]
        self.frame_index = j + 1
        return math.hypot(side, front)

    def numerically_sound(self) -> bool:
        """A cheap per-frame test that the simulation has not blown up: finite velocities, the base between the floor and 2 m."""
        d = self.body.data
        z = d.xpos[self.body.base_body_id, 2]
        return bool(math.isfinite(d.qvel.sum()) and 0.0 < z < 2.0)
