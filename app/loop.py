"""The session clock: one 0.1 s decision at a time, paced to the wall clock, onsets placed at their CPG steps.

Time: one session clock, seconds since ``t0`` (a ``time.perf_counter()`` value).  Decision j
simulates [0.1 j, 0.1 (j + 1)) and its 12 CPG steps cover 8.33 ms each.  Every onset,
timestamped where it was measured, becomes an impulse at the CPG step it falls in
(:class:`ImpulseQueue`).

Pacing: to place an onset at its own step, decision j is computed once every onset before
its end can have arrived, i.e. at wall time ``t0 + 0.1 (j + 1) + source latency``.  The
robot shown therefore trails reality by one decision plus the detector's latency (about
0.1-0.15 s); an onset that still arrives after its step was computed is applied at the next
step and counted as late.  When compute falls behind the wall clock by more than
``behind_warn_s``, the loop says so (window text, Rerun log) and, past ``resync_s``,
re-anchors the clock instead of drifting silently.  The timing decisions are the pure
function :func:`pace`.

Headless runs without ``realtime`` take the onsets from the source's offline schedule and run
as fast as the machine allows.

:class:`DecisionLoop` is that clock and loop, shared by :class:`app.session.Session` (one
robot) and :class:`app.duet.DuetSession` (robots that hear each other). No MuJoCo here: the
command line imports it to build its parsers.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass

import numpy as np

from corob import units
from corob.model.stimulus import onset_steps

__all__ = ["Controls", "pace", "Pacing", "ImpulseQueue", "DecisionLoop", "DISPLAY_MARGIN_S", "close_all"]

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


class DecisionLoop:
    """The session clock and its loop, one 0.1 s decision at a time: what :class:`Session` (one robot)
    and :class:`app.duet.DuetSession` (robots that hear each other) share.

    :meth:`run` starts the speaker and the source on one clock, sets :attr:`display_delay_s`,
    then each decision: paces it to the wall clock (``realtime``, :func:`pace`: a warning past
    ``behind_warn_s``, re-anchoring past ``resync_s``) or feeds the headless source's onsets up to
    its end, applies the keys' requests (reset, pause; :meth:`_between_decisions` for a
    subclass's own), and calls :meth:`_decision`. It stops at ``duration_s``, on :meth:`stop` or
    when ``stop_when()`` says so, and closes the source, the speaker and the score thread
    whatever happens. A subclass provides ``_decision(t_frame, behind)`` and
    ``_reset_in_place(announce)``, and calls :meth:`_init_loop` from its constructor.
    """

    def _init_loop(self, *, source, sinks, realtime: bool, duration_s, controls, sound, beat_sound: bool,
                   record_sound: bool, score_every: int, stop_when, lock, behind_warn_s: float = 0.05,
                   resync_s: float = 0.5) -> None:
        self.source = source
        self.sinks = list(sinks)
        self.realtime = realtime
        self.duration_s = duration_s
        self.controls = controls or Controls()
        self.sound = sound
        self.beat_sound = beat_sound
        self.record_sound = record_sound
        self.score_every = score_every
        self.stop_when = stop_when  # e.g. the window was closed
        self.lock = lock  # the viewer's lock, held while MuJoCo's data is touched
        self.behind_warn_s = behind_warn_s
        self.resync_s = resync_s
        self.queue = ImpulseQueue()
        self.frame = 0
        self.scores: dict = {}
        self.compute_times: list[float] = []  # per decision: robots, impulses, scores
        #: every ``(t_s, kind)`` beat (kind corob.media.sonify.BEAT) and footstep so far, if ``record_sound``
        self.sound_events: list[tuple[float, int]] = []
        #: the source's own beat period, where it knows one (the metronome), for the live scores
        self.period_hint_s = None
        #: how far the window and the speaker trail the session clock: one decision, the input's
        #: latency, the speaker's lead and a margin for the decision's compute (set when the run starts)
        self.display_delay_s = units.DECISION_S + DISPLAY_MARGIN_S
        self._stop = False
        self._t0 = 0.0
        self._shift = 0.0  # total re-anchoring of the clock since the sources were started
        self._offline = None  # the lazy onset schedule of a headless run, if the source has one
        self._stim = np.zeros(units.STEPS_PER_DECISION)
        # In real time the scores run on a worker thread so a frame's compute stays short;
        # headless runs score in line, so their logs are exact.
        self._scorer = None
        self._pending_scores = None

    def stop(self) -> None:
        self._stop = True

    def event(self, text: str, level: str = "INFO") -> None:
        for s in self.sinks:
            s.event(text, level)

    def to_session_time(self, perf_t: float) -> float:
        """A ``time.perf_counter()`` value on the session clock (decision j covers [0.1 j, 0.1 (j + 1)))."""
        return perf_t - self._t0

    def _held(self):
        """The viewer's lock while MuJoCo's data is touched (its render thread reads it); nothing without a window."""
        return self.lock() if self.lock is not None else contextlib.nullcontext()

    def _take_impulses(self) -> list[float]:
        """This decision's impulses into ``self._stim``, and the onset times they came from (none with the
        stimulus switched off)."""
        used = self.queue.take(self.frame, self._stim)
        if not self.controls.stimulus_on:
            self._stim[:] = 0.0
            return []
        return used

    def _between_decisions(self) -> None:
        """A subclass's own requests from the keys, applied before a decision (none here)."""

    def _decision(self, t_frame: float, behind: float) -> None:
        raise NotImplementedError

    def _reset_in_place(self, announce: bool = True) -> None:
        raise NotImplementedError

    def _start_clock(self) -> float:
        """Start the speaker, then the clock and the source; return the source's latency."""
        if self.sound is not None and self.realtime:
            # The output's DAC stamps settle first (about 0.5 s on PulseAudio), so the first
            # footsteps are heard on time; the session clock starts after that.
            if self.sound.start(time.perf_counter()):
                if not self.sound.wait_ready():
                    self.event(f"sound: the output's timing never settled; {self.sound.status}", "WARN")
        self._t0 = time.perf_counter()
        if self.sound is not None:
            self.sound.set_zero(self._t0)
        self._offline = None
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
        self.period_hint_s = getattr(self.source, "period_hint_s", None)
        # Read after start(): an audio input knows its real stream latency only once it is open.
        latency = float(getattr(self.source, "latency_s", 0.0) or 0.0)
        # The speaker's callback fills its blocks ahead of time (its lead): a footstep must be
        # queued before then, so the sound, and the window with it, trail by that much more.
        lead = self.sound.ahead_s() if self.sound is not None and self.sound.active else 0.0
        self.display_delay_s = units.DECISION_S + latency + lead + DISPLAY_MARGIN_S
        if self.sound is not None:
            self.sound.delay_s = self.display_delay_s
        return latency

    def run(self):
        """Run until the duration is reached, ``stop()`` is called or a sink asks to stop."""
        self._reset_in_place(announce=False)
        latency = self._start_clock()
        for s in self.sinks:
            if hasattr(s, "start"):
                s.start(self)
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
                self._between_decisions()
                if self.controls.paused and self.realtime:
                    if self.source is not None:
                        self.source.poll()  # beats during a pause are dropped, not replayed at once
                    time.sleep(units.DECISION_S)
                    self._reanchor(units.DECISION_S)  # the session clock stands still while paused
                    continue
                self._decision(t_frame, behind)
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

    def _score_async(self, fn, *args) -> None:
        """``self.scores = fn(*args)``: in line when headless; in real time on the score thread,
        skipping this window while the last one is still being scored rather than queueing up."""
        if not self.realtime:
            self.scores = fn(*args)
            return
        if self._scorer is None:
            from concurrent.futures import ThreadPoolExecutor

            self._scorer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="corob-scores")
        if self._pending_scores is not None:
            if not self._pending_scores.done():
                return
            self.scores = self._pending_scores.result()
        self._pending_scores = self._scorer.submit(fn, *args)


def close_all(session, prog: str, *, terminal=None, logger=None, viewer=None, wav=None, sounds=None) -> None:
    """What a command does once its session has ended, however it ended (Ctrl-C included): stop the
    terminal's key reader, close the Rerun file and the window, and write the ``--wav`` track of
    every beat and footstep so far (:attr:`DecisionLoop.sound_events`), saying what it wrote."""
    if terminal is not None:
        terminal.stop()
    if logger is not None:
        logger.close()
    if viewer is not None:
        viewer.close()
    if wav is not None:
        import sys

        from corob.media.sonify import SoundSet, mix, write_wav

        t_end = session.frame * units.DECISION_S
        events = session.sound_events
        # A silent run (--sound off) still writes what it would have played.
        heard = sounds if sounds is not None and sounds is not SoundSet.OFF else SoundSet.BOTH
        write_wav(wav, mix(events, t_end + 0.1, sounds=heard))
        print(f"{prog}: wrote {wav} ({t_end:.1f} s: {sum(1 for _, k in events if k < 0)} beats, "
              f"{sum(1 for _, k in events if k >= 0)} footsteps)", file=sys.stderr)
