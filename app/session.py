"""The real-time session: onsets in, impulses at their CPG steps, the robot stepped on time.

Time: one session clock, seconds since ``t0`` (a ``time.perf_counter()`` value).  Decision j
simulates [0.1 j, 0.1 (j + 1)) and its 12 CPG steps cover 8.33 ms each.  Every onset,
timestamped where it was measured, becomes an impulse at the CPG step it falls in.

Pacing: to place an onset at its own step, decision j is computed once every onset before
its end can have arrived, i.e. at wall time ``t0 + 0.1 (j + 1) + source latency``.  The
robot shown therefore trails reality by one decision plus the detector's latency (about
0.1-0.15 s); an onset that still arrives after its step was computed is applied at the next
step and counted as late.  When compute falls behind the wall clock by more than
``behind_warn_s``, the session says so (window text, Rerun log) and, past ``resync_s``,
re-anchors the clock instead of drifting silently.  The timing decisions are the pure
function :func:`pace`.

Headless runs without ``realtime`` take all onsets up front (``source.offline``) and run as
fast as the machine allows.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from corob import units
from corob.measures import analysis
from corob.media.sonify import BEAT
from corob.model.stimulus import onset_steps
from corob.sim.body import Footsteps, StepRecorder
from corob.sim.robot import Robot

__all__ = ["Controls", "pace", "Pacing", "ImpulseQueue", "SyncTracker", "Session", "FrameRecord", "DISPLAY_MARGIN_S"]

#: The window and the speaker trail the session clock by one decision plus the input's latency
#: plus this: room for the decision's compute (p99 a few ms) and a late poll.
DISPLAY_MARGIN_S = 0.03


@dataclass
class Controls:
    """The live controls (keys in the viewer or terminal).  theta_C in action units."""

    i_dc: float = 0.5
    theta_c: float = 0.0
    stimulus_on: bool = True
    paused: bool = False
    i_dc_step: float = 0.05
    theta_c_step: float = 0.01
    reset_requested: bool = False
    next_preset_requested: bool = False

    def apply(self, key: str) -> str | None:
        """Apply a control key ('up', 'down', 'left', 'right', 'r', 'p', 's', 'n'); returns what changed."""
        if key == "up":
            self.i_dc = round(min(1.5, self.i_dc + self.i_dc_step), 6)
            return f"I_DC {self.i_dc:.2f}"
        if key == "down":
            self.i_dc = round(max(0.0, self.i_dc - self.i_dc_step), 6)
            return f"I_DC {self.i_dc:.2f}"
        if key == "right":
            self.theta_c = round(min(0.2, self.theta_c + self.theta_c_step), 6)
            return f"theta_C {self.theta_c:+.3f}"
        if key == "left":
            self.theta_c = round(max(-0.2, self.theta_c - self.theta_c_step), 6)
            return f"theta_C {self.theta_c:+.3f}"
        if key == "p":
            self.paused = not self.paused
            return "paused" if self.paused else "running"
        if key == "s":
            self.stimulus_on = not self.stimulus_on
            return "stimulus on" if self.stimulus_on else "stimulus off"
        if key == "r":
            self.reset_requested = True
            return "reset"
        if key == "n":
            self.next_preset_requested = True
            return "next preset"
        return None


@dataclass(frozen=True)
class Pacing:
    """What :func:`pace` decides for one decision."""

    sleep_s: float  #: wait this long before computing the decision (0: compute now)
    behind_s: float  #: how far compute is behind the wall clock (0 when on time)
    resync: bool  #: re-anchor the clock (behind by more than the resync limit)


def pace(frame: int, t0: float, now: float, *, decision_s: float = units.DECISION_S, latency_s: float = 0.0,
         resync_s: float = 0.5) -> Pacing:
    """When to compute decision ``frame`` of a session started at ``t0``, given the wall time ``now``.

    Its deadline is ``t0 + decision_s (frame + 1) + latency_s``: the end of its interval plus
    the input's latency, so every onset inside it has arrived.  Early: sleep until then.
    Late: compute at once and report how late; later than ``resync_s``: re-anchor.
    """
    due = t0 + decision_s * (frame + 1) + latency_s
    if now < due:
        return Pacing(due - now, 0.0, False)
    behind = now - due
    return Pacing(0.0, behind, behind > resync_s)


class ImpulseQueue:
    """Onset times (s on the session clock) waiting to become impulses at their CPG steps."""

    def __init__(self):
        self._pending: list[float] = []
        self.late = 0
        self.total = 0

    def push(self, times) -> None:
        for t in times:
            if math.isfinite(t):
                self._pending.append(float(t))
                self.total += 1
        self._pending.sort()

    def shift(self, seconds: float) -> None:
        """Move every waiting onset by ``seconds``."""
        self._pending = [t + seconds for t in self._pending]

    def take(self, frame: int, out: np.ndarray) -> list[float]:
        """Fill ``out`` (12,) with the impulses of decision ``frame``; returns the onset times used.

        An onset in step k of this decision sets out[k]; one whose step is already past (it
        arrived late) goes to out[0] and is counted in :attr:`late`.
        """
        spd = units.STEPS_PER_DECISION
        first = frame * spd
        end_s = units.steps_to_s(first + spd)
        out[:] = 0.0
        used = []
        while self._pending and self._pending[0] < end_s - 1e-12:
            t = self._pending.pop(0)
            k = int(onset_steps(t)) - first
            if k < 0:
                self.late += 1
                k = 0
            out[min(k, spd - 1)] = 1.0
            used.append(t)
        return used


class SyncTracker:
    """Live entrainment scores over a sliding window of the neurons and the onsets.

    Every update: the gait period (true autocorrelation lag), the paper's wavelet sync at the
    stimulus period (mean over the last second), the PLV of gait events against onsets, and
    the n:m locking (corob's own measures, :mod:`corob.measures.analysis`).
    """

    def __init__(self, window_s: float = 8.0):
        self.window_steps = int(round(window_s / units.STEP_S))
        self._ring = np.zeros((self.window_steps, 4, 3))
        self._n = 0  # steps written so far
        self.onsets: deque = deque()
        self.t_end = 0.0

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
        self.t_end = t_end
        t_start = t_end - units.steps_to_s(min(self._n, self.window_steps))
        while self.onsets and self.onsets[0] < t_start:
            self.onsets.popleft()

    def copy(self) -> "SyncTracker":
        """A snapshot to score on another thread while this one keeps filling."""
        other = SyncTracker.__new__(SyncTracker)
        other.window_steps, other._n, other.t_end = self.window_steps, self._n, self.t_end
        other._ring = self._ring.copy()
        other.onsets = deque(self.onsets)
        return other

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

    def scores(self, period_hint_s: float | None = None) -> dict:
        u = self.window()
        n = len(u)
        out = {"gait_period_s": 0.0, "sync": 0.0, "plv": 0.0, "nm": "", "nm_index": 0.0, "stim_period_s": 0.0}
        if n < units.s_to_steps(2.0):  # too little gait to measure yet
            return out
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


class Session:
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
        self.robot = robot
        self.source = source
        self.sinks = list(sinks)
        self.realtime = realtime
        self.duration_s = duration_s
        self.controls = controls or Controls()
        self.seed = seed
        self.behind_warn_s = behind_warn_s
        self.resync_s = resync_s
        self.score_every = score_every
        self.queue = ImpulseQueue()
        self.tracker = SyncTracker()
        self.lock = lock  # the viewer's lock, held while MuJoCo's data is touched
        self.stop_when = stop_when  # e.g. the window was closed
        self.next_robot = next_robot  # () -> (Robot, name) for the "next preset" key
        self.frame = 0
        self.scores: dict = {}
        self.compute_times: list[float] = []  # per decision: robot, impulses, scores
        self.frame_times: list[float] = []  # per decision: all of it, logging and window included
        self._stop = False
        self._t0 = 0.0
        self._shift = 0.0  # total re-anchoring of the clock since the sources were started
        self._stim = np.zeros(units.STEPS_PER_DECISION)
        # In real time the scores (FFTs over an 8 s window, a few ms) run on a worker thread so
        # a frame's compute stays short; headless runs score in line, so their logs are exact.
        self._scorer = None
        self._pending_scores = None
        self._tr_u = np.empty((units.STEPS_PER_DECISION, 12, 1))
        self._tr_out = np.zeros((units.STEPS_PER_DECISION, 4, 1))
        self.sound = sound
        self.beat_sound = beat_sound
        self.record_sound = record_sound
        #: every ``(t_s, kind)`` beat (kind corob.media.sonify.BEAT) and footstep (leg) so far, if ``record_sound``
        self.sound_events: list[tuple[float, int]] = []
        self.touchdown_count = 0
        #: how far the window and the speaker trail the session clock: one decision, the input's
        #: latency and a margin for the decision's compute (set when the run starts)
        self.display_delay_s = units.DECISION_S + DISPLAY_MARGIN_S
        self._steps = StepRecorder(robot.body)
        self._feet = Footsteps(robot.body.timestep_s)

    def stop(self) -> None:
        self._stop = True

    def event(self, text: str, level: str = "INFO") -> None:
        for s in self.sinks:
            s.event(text, level)

    def reset(self) -> None:
        self.robot.reset(self.seed, burn_in_i_dc=self.controls.i_dc, theta_c=self.controls.theta_c)

    def run(self) -> "Session":
        """Run until the duration is reached, ``stop()`` is called or a sink asks to stop."""
        self._reset_in_place(announce=False)
        self._offline = None  # the lazy onset schedule of a headless run, if the source has one
        if self.sound is not None and self.realtime:
            # The output's DAC stamps settle first (about 0.5 s on PulseAudio), so the first
            # footsteps are heard on time; the session clock starts after that.
            if self.sound.start(time.perf_counter()):
                if not self.sound.wait_ready():
                    self.event(f"sound: the output's timing never settled; {self.sound.status}", "WARN")
        self._t0 = time.perf_counter()
        if self.sound is not None:
            self.sound.set_zero(self._t0)
        if self.source is not None:
            if self.realtime:
                self.source.start(self._t0)
            else:
                # A source that schedules lazily (the metronome) is read one decision at a time, so
                # memory does not grow with the duration; others (a file) give their onsets at once.
                stream = getattr(self.source, "offline_stream", None)
                self._offline = stream() if stream is not None else None
                if self._offline is None:
                    self.queue.push(self.source.offline(self.duration_s or 60.0))
        # Read after start(): an audio input knows its real stream latency only once it is open.
        latency = float(getattr(self.source, "latency_s", 0.0) or 0.0)
        # The speaker's callback fills its blocks ahead of time (its lead): a footstep must be
        # queued before then, so the sound, and the window with it, trail by that much more.
        lead = self.sound.ahead_s() if self.sound is not None and self.sound.active else 0.0
        self.display_delay_s = units.DECISION_S + latency + lead + DISPLAY_MARGIN_S
        if self.sound is not None:
            self.sound.delay_s = self.display_delay_s
        for s in self.sinks:
            if hasattr(s, "start"):
                s.start(self)
        hint = getattr(self.source, "period_hint_s", None)
        spd = units.STEPS_PER_DECISION
        try:
            while not self._stop and not (self.stop_when is not None and self.stop_when()):
                t_frame = units.steps_to_s(self.frame * spd)
                if self.duration_s is not None and t_frame >= self.duration_s - 1e-9:
                    break
                behind = 0.0
                if self.realtime:
                    p = pace(self.frame, self._t0, time.perf_counter(), latency_s=latency, resync_s=self.resync_s)
                    if p.sleep_s > 0:
                        time.sleep(p.sleep_s)
                    behind = p.behind_s
                    if p.resync:
                        self.event(f"compute fell {behind:.2f} s behind real time; clock re-anchored", "WARN")
                        self._reanchor(behind)
                    elif behind > self.behind_warn_s:
                        self.event(f"behind real time by {behind * 1000:.0f} ms", "WARN")
                    if self.source is not None and not self.controls.paused:
                        # Sources stamp onsets against the clock zero they were started with.
                        self.queue.push([t - self._shift for t in self.source.poll()])
                elif self._offline is not None:
                    t_next = t_frame + units.DECISION_S
                    self.queue.push(self._offline.until(t_next if self.duration_s is None
                                                        else min(t_next, self.duration_s)))
                if self.controls.reset_requested:
                    self.controls.reset_requested = False
                    self._reset_in_place()
                if self.controls.next_preset_requested:
                    self.controls.next_preset_requested = False
                    if self.next_robot is not None:
                        self.robot, name = self.next_robot()
                        self._reset_in_place()
                        self.event(f"preset {name}")
                if self.controls.paused:
                    if self.realtime:
                        if self.source is not None:
                            self.source.poll()  # beats during a pause are dropped, not replayed at once
                        time.sleep(units.DECISION_S)
                        self._reanchor(units.DECISION_S)  # the session clock stands still while paused
                        continue
                self._decision(t_frame, behind, hint)
        finally:
            if self.source is not None and self.realtime:
                self.source.stop()
            if self.sound is not None:
                self.sound.stop()
            if self._scorer is not None:
                self._scorer.shutdown(wait=True)
                if self._pending_scores is not None and self._pending_scores.done():
                    self.scores = self._pending_scores.result()
        return self

    def _reanchor(self, seconds: float) -> None:
        """Move the session clock's zero later by ``seconds`` (after a stall or a pause).

        Onsets already queued were placed against the old zero: they move with it.
        """
        self._t0 += seconds
        self._shift += seconds
        self.queue.shift(-seconds)
        if self.sound is not None:
            self.sound.shift(seconds)

    def to_session_time(self, perf_t: float) -> float:
        """A ``time.perf_counter()`` value on the session clock (decision j covers [0.1 j, 0.1 (j + 1)))."""
        return perf_t - self._t0

    def _reset_in_place(self, announce: bool = True) -> None:
        """Reset the robot (under the viewer's lock: its render thread reads MjData) and the live scores."""
        if self.lock is not None:
            with self.lock():
                self.reset()
        else:
            self.reset()
        self.tracker = SyncTracker(self.tracker.window_steps * units.STEP_S)
        self._feet.reset(self.robot.body.foot_contacts())
        if announce:
            self.event("reset")

    def _decision(self, t_frame: float, behind: float, hint) -> None:
        c0 = time.perf_counter()
        used = self.queue.take(self.frame, self._stim)
        if not self.controls.stimulus_on:
            self._stim[:] = 0.0
            used = []
        stim = self._stim if self.robot.has_filter else None
        rec_steps = self._steps
        rec_steps.clear()
        if self.lock is not None:
            with self.lock():
                self.robot.frame(self.controls.i_dc, self.controls.theta_c, stim, tr_u=self._tr_u,
                                 tr_out=self._tr_out, observer=rec_steps, observe_every=1)
        else:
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
            self._score(hint)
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

    def _score(self, hint) -> None:
        if not self.realtime:
            self.scores = self.tracker.scores(hint)
            return
        if self._scorer is None:
            from concurrent.futures import ThreadPoolExecutor

            self._scorer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="corob-scores")
        if self._pending_scores is not None:
            if not self._pending_scores.done():
                return  # still busy with the last window: skip this one rather than queue up
            self.scores = self._pending_scores.result()
        self._pending_scores = self._scorer.submit(self.tracker.copy().scores, hint)
