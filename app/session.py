"""The real-time session: one robot stepped on the session clock (:mod:`app.loop`), its live scores and records.

Each decision the onsets that fell in it become impulses at their CPG steps, the robot runs it,
its footsteps go to the speaker, and the sinks (Rerun, the window) get a :class:`FrameRecord`;
:class:`SyncTracker` keeps the last seconds of gait and onsets for the live sync scores.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from corob import units
from corob.measures import analysis
from corob.media.sonify import BEAT
from corob.sim.body import Footsteps, StepRecorder
from corob.sim.robot import Robot

from .loop import Controls, DecisionLoop

__all__ = ["SyncTracker", "Session", "FrameRecord", "lock_text"]


class SyncTracker:
    """Live entrainment scores over a sliding window of the neurons and the onsets.

    Every update: the gait period (true autocorrelation lag), the paper's wavelet sync at the
    stimulus period (mean over the last second), the PLV of gait events against onsets, the
    n:m locking, and since when the gait has been locked to the beats without a break
    (:func:`corob.measures.analysis.beat_lock`; corob's own measures, :mod:`corob.measures.analysis`).
    The lock looks further back than the window: the gait events of one limb and the onsets of
    the last :data:`LOCK_MEMORY_S` are kept.
    """

    #: How far back the lock is followed, s.
    LOCK_MEMORY_S = 300.0
    #: Gait events are read off the newest this many seconds, and kept once this far from its ends.
    _EVENT_SPAN_S, _EVENT_EDGE_S = 2.0, 0.25

    def __init__(self, window_s: float = 8.0):
        self.window_steps = int(round(window_s / units.STEP_S))
        self._ring = np.zeros((self.window_steps, 4, 3))
        self._n = 0  # steps written so far
        self.onsets: deque = deque()
        self.t_end = 0.0
        self.lock_events: deque = deque()  # gait events of limb 0 (LH), s
        self.lock_onsets: deque = deque()

    def add(self, u_steps: np.ndarray, onsets, t_end: float) -> None:
        """Append one decision's u (12, 4, 3) and its onset times; ``t_end`` = the session time at its end."""
        k = len(u_steps)
        i = self._n % self.window_steps
        if i + k <= self.window_steps:
            self._ring[i:i + k] = u_steps
        else:
            cut = self.window_steps - i
            self._ring[i:] = u_steps[:cut]
            self._ring[:k - cut] = u_steps[cut:]
        self._n += k
        self.onsets.extend(onsets)
        self.lock_onsets.extend(onsets)
        self.t_end = t_end
        t_start = t_end - units.steps_to_s(min(self._n, self.window_steps))
        while self.onsets and self.onsets[0] < t_start:
            self.onsets.popleft()
        self._add_events()
        for q in (self.lock_onsets, self.lock_events):
            while q and q[0] < t_end - self.LOCK_MEMORY_S:
                q.popleft()

    def _add_events(self) -> None:
        """The newest gait events of limb 0, each kept once (a span's ends can cut or fake a peak)."""
        span = min(self._n, int(round(units.s_to_steps(self._EVENT_SPAN_S))), self.window_steps)
        if span < units.s_to_steps(1.0):
            return
        # The newest rows of the ring, without turning the whole window round every decision.
        u = self._ring[np.arange(self._n - span, self._n) % self.window_steps]
        t0 = self.t_end - units.steps_to_s(span)
        ev = analysis.lock_events(u, t0_s=t0)
        last = self.lock_events[-1] if self.lock_events else -np.inf
        for t in ev:
            if t0 + self._EVENT_EDGE_S <= t <= self.t_end - self._EVENT_EDGE_S and t > last + 1.5 * units.STEP_S:
                self.lock_events.append(float(t))
                last = t

    def copy(self) -> "SyncTracker":
        """A snapshot to score on another thread while this one keeps filling."""
        other = SyncTracker.__new__(SyncTracker)
        other.window_steps, other._n, other.t_end = self.window_steps, self._n, self.t_end
        other._ring = self._ring.copy()
        other.onsets = deque(self.onsets)
        other.lock_events, other.lock_onsets = deque(self.lock_events), deque(self.lock_onsets)
        return other

    def lock(self) -> analysis.BeatLock:
        """Since when the gait has been locked to the beats (:func:`corob.measures.analysis.beat_lock`)."""
        return analysis.beat_lock(np.asarray(self.lock_events), np.asarray(self.lock_onsets))

    def window(self) -> np.ndarray:
        """The window's u in time order, shape (n, 4, 3)."""
        if self._n < self.window_steps:
            return self._ring[:self._n]
        return np.roll(self._ring, -(self._n % self.window_steps), axis=0)

    def stimulus_period_s(self, hint: float | None) -> float | None:
        if hint:
            return hint
        if len(self.onsets) < 3:
            return None
        d = np.diff(np.asarray(self.onsets))
        return float(np.median(d)) if d.size else None

    def scores(self, period_hint_s: float | None = None, lock: analysis.BeatLock | None = None) -> dict:
        """The live scores; ``lock``: :meth:`lock`, where the caller has it already."""
        u = self.window()
        n = len(u)
        out = {"gait_period_s": 0.0, "sync": 0.0, "plv": 0.0, "nm": "", "nm_index": 0.0, "stim_period_s": 0.0,
               "locked_since_s": None, "lock_nm": "", "lock_after_beats": None, "locked": 0.0}
        if n < units.s_to_steps(2.0):  # too little gait to measure yet
            return out
        lock = self.lock() if lock is None else lock
        out.update(locked_since_s=lock.since_s, lock_nm=lock.nm, lock_after_beats=lock.after_beats,
                   locked=1.0 if lock.locked else 0.0)
        t0 = self.t_end - units.steps_to_s(n)
        out["gait_period_s"] = units.steps_to_s(analysis.period_steps(u))
        tin = self.stimulus_period_s(period_hint_s)
        if tin:
            out["stim_period_s"] = tin
            sync = analysis.wavelet_sync(u, tin)
            out["sync"] = float(np.mean(sync[-int(1.0 / units.STEP_S):]))
            if len(self.onsets) >= 2:
                plvs, nm = analysis.limb_locking(u, self.onsets, t0_s=t0, period_s=period_hint_s or None)
                out["plv"] = float(np.mean(plvs))
                out["nm"] = f"{nm.n}:{nm.m}" if nm.n else ""
                out["nm_index"] = float(nm.index)
        return out


def lock_text(scores: dict) -> str:
    """The lock in words: "locked 1:1 after 3 beats" (3 beats of this tempo before it locked), or "not locked"."""
    if scores.get("locked_since_s") is None:
        return "not locked"
    k = scores.get("lock_after_beats")
    after = f" after {k:.0f} beat{'' if round(k) == 1 else 's'}" if k is not None else ""
    return f"locked {scores.get('lock_nm', '')}{after}"


@dataclass
class FrameRecord:
    """One decision as the session logs it."""

    frame: int
    t_s: float  #: session time at the decision's start
    stim: np.ndarray  #: (12,) impulses
    lowpass: np.ndarray  #: (12,) I_f after each step (0 without a filter)
    u: np.ndarray  #: (12, 4, 3) CPG states after each step
    filter_u: np.ndarray | None  #: (6,) filter neurons at the end
    targets_rad: np.ndarray  #: (3, 4)
    joints_rad: np.ndarray  #: (3, 4)
    contacts: np.ndarray  #: (4,) bool
    compute_s: float
    behind_s: float
    controls: dict = field(default_factory=dict)
    onsets: tuple = ()  #: session times (s) of the onsets that became this decision's impulses
    #: (substeps, nq) the body's qpos after each physics step (the window plays them back)
    qpos_steps: np.ndarray | None = None
    #: ``(t_s, leg)`` foot touchdowns in this decision, to the physics step (leg 0..3, CPG order)
    touchdowns: tuple = ()


class Session(DecisionLoop):
    """Run a :class:`~corob.sim.robot.Robot` against an onset source, in real time or as fast as possible.

    ``source``: an ``app.onsets.OnsetSource`` or None; ``sinks``: objects with
    ``frame(record, scores, body)`` and ``event(text, level)`` (the Rerun logger, the viewer);
    ``realtime``: pace to the wall clock; ``duration_s``: stop after that much session time
    (None: until ``stop()``).  ``sound``: an :class:`app.sound.SoundOut` (footsteps, and
    beats when ``beat_sound``) played :attr:`display_delay_s` behind the session clock, as the
    window shows the robot; ``record_sound``: keep every beat and footstep in
    :attr:`sound_events` (for ``--wav``).  Sinks with a ``start(session)`` method get it once
    the clock has started.
    """

    def __init__(self, robot: Robot, source=None, *, sinks=(), realtime: bool = False, duration_s: float | None = 20.0,
                 controls: Controls | None = None, seed: int = 111, behind_warn_s: float = 0.05,
                 resync_s: float = 0.5, score_every: int = 5, lock=None, stop_when=None, next_robot=None,
                 sound=None, beat_sound: bool = True, record_sound: bool = False):
        self._init_loop(source=source, sinks=sinks, realtime=realtime, duration_s=duration_s, controls=controls,
                        sound=sound, beat_sound=beat_sound, record_sound=record_sound, score_every=score_every,
                        stop_when=stop_when, lock=lock, behind_warn_s=behind_warn_s, resync_s=resync_s)
        self.robot = robot
        self.seed = seed
        self.tracker = SyncTracker()
        self.next_robot = next_robot  # () -> (Robot, name) for the "next preset" key
        self.frame_times: list[float] = []  # per decision: all of it, logging and window included
        self._tr_u = np.empty((units.STEPS_PER_DECISION, 12, 1))
        self._tr_out = np.zeros((units.STEPS_PER_DECISION, 4, 1))
        self.touchdown_count = 0
        self._steps = StepRecorder(robot.body)
        self._feet = Footsteps(robot.body.timestep_s)

    def reset(self) -> None:
        self.robot.reset(self.seed, burn_in_i_dc=self.controls.i_dc, theta_c=self.controls.theta_c)

    def _between_decisions(self) -> None:
        if self.controls.next_preset_requested:
            self.controls.next_preset_requested = False
            if self.next_robot is not None:
                self.robot, name = self.next_robot()
                self._reset_in_place()
                self.event(f"preset {name}")

    def _reset_in_place(self, announce: bool = True) -> None:
        """Reset the robot (under the viewer's lock: its render thread reads MjData) and the live scores."""
        with self._held():
            self.reset()
        self.tracker = SyncTracker(self.tracker.window_steps * units.STEP_S)
        self._feet.reset(self.robot.body.foot_contacts())
        if announce:
            self.event("reset")

    def _decision(self, t_frame: float, behind: float) -> None:
        c0 = time.perf_counter()
        used = self._take_impulses()
        stim = self._stim if self.robot.has_filter else None
        rec_steps = self._steps
        rec_steps.clear()
        with self._held():
            self.robot.frame(self.controls.i_dc, self.controls.theta_c, stim, tr_u=self._tr_u, tr_out=self._tr_out,
                             observer=rec_steps, observe_every=1)
        body = self.robot.body
        # A contact row is read after its physics step and shows the state at that step's start.
        k, leg = self._feet.update(rec_steps.contacts[:rec_steps.n])
        steps_at = [(t_frame + float(i) * body.timestep_s, int(g)) for i, g in zip(k, leg)]
        self.touchdown_count += len(steps_at)
        sounds = steps_at + ([(float(t), BEAT) for t in used] if self.beat_sound else [])
        if self.sound is not None and sounds:
            self.sound.play(sounds)
        if self.record_sound:
            self.sound_events.extend([(float(t), BEAT) for t in used] + steps_at)
        u = self._tr_u[:, :, 0].reshape(units.STEPS_PER_DECISION, 4, 3).copy()
        self.tracker.add(u, used, t_frame + units.DECISION_S)
        if self.frame % self.score_every == self.score_every - 1:
            # In real time the score thread gets a copy: the next decisions add to the tracker meanwhile.
            tracker = self.tracker.copy() if self.realtime else self.tracker
            self._score_async(tracker.scores, self.period_hint_s)
        lowpass = self.robot.lowpass_trace.copy()
        compute = time.perf_counter() - c0
        self.compute_times.append(compute)
        rec = FrameRecord(frame=self.frame, t_s=t_frame, stim=self._stim.copy(), lowpass=lowpass, u=u,
                          filter_u=None if not self.robot.has_filter else self.robot.filter_u[:, 0].copy(),
                          targets_rad=self.robot.targets_rad.copy(), joints_rad=body.joint_angles().copy(),
                          contacts=body.foot_contacts(), compute_s=compute, behind_s=behind,
                          controls={"i_dc": self.controls.i_dc, "theta_c": self.controls.theta_c,
                                    "stimulus_on": self.controls.stimulus_on},
                          onsets=tuple(used), qpos_steps=rec_steps.qpos[:rec_steps.n].copy(),
                          touchdowns=tuple(steps_at))
        for s in self.sinks:
            s.frame(rec, self.scores, body)
        self.frame_times.append(time.perf_counter() - c0)
        if not self.robot.numerically_sound():
            reason = body.instability() or "the body left the floor or the state diverged"
            self.event(f"simulation unstable ({reason}); resetting", "ERROR")
            self._reset_in_place()
        self.frame += 1
