"""The robot: a CPG (and its filter) driving the MuJoCo body, one 0.1 s decision at a time.

One decision (docs/model.md §2.2-2.4), in :meth:`Robot.frame`:

1. the body's tilt at its start (:meth:`Body.tilt`) gives the feedback into neurons A and B
   (docs/model.md §2.4);
2. the CPG side (:class:`corob.model.cpg.Controller`) runs its 12 steps, with the filter and this
   decision's 12 stimulus samples, and turns the change of h(u_A), h(u_B) over the decision
   into leg and knee targets (``2 ramp S0(2 amp (old - new)) + zero``, plus theta_C on the leg;
   1 action unit = 90 degrees; no left/right sign flip, as the body is mirror-symmetric,
   docs/model.md §11.2 item 4);
3. the body moves the targets from the previous decision's to the new ones in
   ``interp_chunks`` equal steps across the decision's physics steps
   (:meth:`Body.step_decision_ramped`).

The robot only composes the two sides: the controller never sees MuJoCo, the body never sees
the CPG.

Step 3's ramp is corob's choice: the reference's Unity joints got a new target every 0.1 s. Targets
that jump (up to 0.9 rad at the knee) drive the stiff servo into impacts: on the paper's 38
champions 29 stay upright with jumps, 34 with 4-step ramps (``benchmarks``/tests record it).

The evaluation (:mod:`corob.sim.evaluate`) and the real-time app both step a :class:`Robot`, so
what a user plays with is exactly what was evolved and scored.
"""

from __future__ import annotations

import math

import numpy as np

from corob import units
from corob.model.cpg import BURN_IN_STEPS, CPG, Controller
from corob.sim.body import Body, standing_pose

__all__ = ["Robot", "RAMP_FRAMES", "BURN_IN_STEPS"]

#: Frames of the amplitude ramp at the start of a run (docs/model.md §2.2: ramp = j / 20).
RAMP_FRAMES = 20


class Robot:
    """A CPG genome (and optional filter) driving a compiled :class:`~corob.sim.body.Body`.

    ``Robot(genome, body, filter=None, interp_chunks=4)``; call :meth:`reset` before the first
    :meth:`frame`.  After a frame, ``u`` (12, 1) holds the CPG state in the kernel layout
    (row 3 * limb + neuron), ``filter_u`` (6, 1) the filter's, ``targets_rad`` (3, 4) the
    targets just sent (rows hip, leg, knee), ``lowpass`` the filtered stimulus I_f and
    ``lowpass_trace`` (12,) I_f after each of the decision's steps.
    """

    def __init__(self, genome, body: Body, filter=None, interp_chunks: int = 4, adaptive=None):
        if interp_chunks < 1 or body.substeps % interp_chunks:
            raise ValueError(f"interp_chunks must divide the {body.substeps} physics steps of a decision, "
                             f"got {interp_chunks}")
        self.cpg = CPG(genome, filter)
        self.controller = Controller(self.cpg)
        self.body = body
        self.interp_chunks = interp_chunks
        self._lk_ids = np.concatenate([body.actuator_ids[1], body.actuator_ids[2]])
        self.frame_index = 0
        # corob's adaptive time scale (corob.model.adaptive), None for the paper's fixed CPG: c on the
        # CPG's time constants, retuned from the beats each decision.
        self.adaptive = adaptive
        self._adapter = None
        self.time_scale = 1.0

    @property
    def has_filter(self) -> bool:
        return self.cpg.filter is not None

    @property
    def stepper(self):
        """The controller's kernel buffers (None before :meth:`reset`)."""
        return self.controller.stepper

    def reset(self, seed: int, filter_seed: int | None = None, *, burn_in_i_dc: float = 1.0,
              theta_c: float = 0.0, burn_in_steps: int = BURN_IN_STEPS) -> None:
        """Seed the CPG (docs/model.md §11.1 item 3), burn it in (filter uncoupled, docs/model.md §11.1 item 5), stand the body in the genome's pose."""
        self.controller.reset(seed, filter_seed, burn_in_i_dc=burn_in_i_dc, burn_in_steps=burn_in_steps)
        self.hip_rad, leg, knee = standing_pose(self.cpg.genome.body, theta_c)
        self.body.reset(self.hip_rad, leg, knee)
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

    @property
    def lowpass_trace(self) -> np.ndarray:
        """(12,) I_f after each step of the last decision, from the kernel (zeros without a filter)."""
        return self.controller.lowpass_trace[:, 0]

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
        body = self.body
        j = self.frame_index
        ramp = j / RAMP_FRAMES if j < RAMP_FRAMES else 1.0
        side, front = body.tilt()
        ctl = self.controller
        trace = ctl.u_trace if tr_u is None else tr_u
        new = ctl.decide(side, front, i_dc, theta_c, ramp, stimulus, cpg_dt=units.DT_CU / self.time_scale,
                         tr_u=trace, tr_out=tr_out)
        if self._adapter is not None:
            self.time_scale = self._adapter.update(trace, None if stimulus is None else ctl.last_stimulus)
        prev = self._prev
        body.step_decision_ramped(self._lk_ids, prev, new, self.interp_chunks, observer=observer,
                                  observe_every=observe_every, frame=j)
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
