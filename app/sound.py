"""The session's sound through the speaker: beat clicks and the robot's footsteps.

The window shows the robot ``delay_s`` behind the session clock (a decision is computed
once all its onsets have arrived, see :mod:`app.session`), so the sound is played on the
same delay: a footstep at session time t is heard at t + ``delay_s``, exactly when the
window shows that foot land, and a metronome beat is heard when the window flashes it.
A person then hears clicks and knocks fall together when the robot is in step.

Placement is by the output's DAC stamps (:class:`app.audio.OutputClock`); the stream
callback only mixes the waveforms of :mod:`corob.media.sonify` into its block.  ``play()`` from
any thread queues events; an event that reaches the callback after its time is played at
once and counted in :attr:`SoundOut.late`.
"""

from __future__ import annotations

import bisect
import threading
import time

import numpy as np

from corob.errors import UserError
from corob.media.sonify import BEAT, VOICES, SoundSet, click, waveform

__all__ = ["SoundOut"]


class SoundOut:
    """Beat clicks and footsteps on an output device (None: the default).

    ``sounds``: which kinds sound; ``delay_s``: session time to speaker time.  ``start(t0)``
    opens the stream (False, with :attr:`status` saying why, when there is no sound);
    ``play(events)`` queues ``(t_s, kind)`` pairs (kind :data:`corob.media.sonify.BEAT` or a leg
    0..3); ``shift(s)`` follows a re-anchored session clock; ``stop()`` closes.
    """

    BLOCK = 256
    #: Give up waiting for the output's time stamps to settle after this long.
    READY_TIMEOUT_S = 5.0

    def __init__(self, sounds: SoundSet = SoundSet.BOTH, *, delay_s: float = 0.15, device=None):
        if not (np.isfinite(delay_s) and delay_s >= 0):
            raise UserError(f"delay_s must be a finite number of seconds >= 0, got {delay_s!r}")
        self.sounds = sounds
        self.delay_s = float(delay_s)
        self.device = device
        self.status = "not started"
        self.late = 0  # events that reached the speaker after their time
        self.played = 0
        #: per played event: speaker time minus event time (s); delay_s when on time
        self.lags_s: list[float] = []
        self._lock = threading.Lock()
        self._pending: list[tuple[float, int, float]] = []  # (session time, kind, perf_counter when queued)
        #: per played event: from being queued to the callback that mixed it (s)
        self.pickups_s: list[float] = []
        self._stream = None
        self._clock = None
        #: how far ahead of the speaker the callback fills its blocks (s), a slowly decaying maximum
        self.lead_s: float | None = None
        self._rate = 0.0

    @property
    def active(self) -> bool:
        return self._stream is not None

    @property
    def glitches(self) -> int:
        return self._clock.glitches if self._clock is not None else 0

    def start(self, t0: float) -> bool:
        from .audio import start_output

        if self.sounds is SoundSet.OFF:
            self.status = "off (--sound off)"
            return False
        out = start_output(self._callback_factory, t0, device=self.device, blocksize=self.BLOCK,
                           attach=lambda clock: setattr(self, "_clock", clock))
        self._stream, self._clock, self._rate = out.stream, out.clock, out.sample_rate
        if out.stream is None:  # the session runs on, silent
            self.status = out.status
            return False
        self.status = f"{self.sounds.value} on {out.name} at {out.sample_rate:g} Hz"
        return True

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Wait until the output's DAC stamps have settled (about 0.5 s on PulseAudio)."""
        deadline = time.perf_counter() + (self.READY_TIMEOUT_S if timeout_s is None else timeout_s)
        while self._clock is not None and not self._clock.ready:
            if time.perf_counter() > deadline:
                return False
            time.sleep(0.01)
        if self._clock is not None:
            time.sleep(0.1)  # a few settled callbacks, to measure their lead
        return self._clock is not None

    def summary(self) -> str:
        """One line: what played, how many late, and the delay from event to speaker."""
        if not self.active and not self.played:
            return self.status
        lags = np.asarray(self.lags_s)
        lag = f", event to speaker median {np.median(lags) * 1000:.0f} ms (max {lags.max() * 1000:.0f})" if lags.size else ""
        return (f"{self.status}, {self.delay_s * 1000:.0f} ms behind the session clock as the window; "
                f"{self.played} sounds, {self.late} late{lag}")

    def ahead_s(self) -> float:
        """How long before its time an event must be queued: the callback's measured lead
        (after :meth:`wait_ready`) and one block."""
        block = self.BLOCK / self._rate if self._rate else 0.0
        return (self.lead_s or 0.0) + block

    def set_zero(self, t0: float) -> None:
        """The session clock's zero (a ``time.perf_counter()`` value), once the session starts it."""
        if self._clock is not None:
            self._clock.t0 = float(t0)

    def shift(self, seconds: float) -> None:
        """The session clock's zero moved later by ``seconds``: so does the speaker's."""
        if self._clock is not None:
            self._clock.t0 += seconds

    def play(self, events) -> None:
        """Queue ``(t_s, kind)`` events (session time); kinds not in :attr:`sounds` are skipped."""
        now = time.perf_counter()
        keep = [(float(t), int(k), now) for t, k in events
                if (self.sounds.beats if int(k) == BEAT else self.sounds.steps)]
        if not keep or self._stream is None:
            return
        with self._lock:
            for ev in keep:
                bisect.insort(self._pending, ev)

    def stop(self) -> None:
        from .audio import close_stream

        stream, self._stream = self._stream, None
        close_stream(stream)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    def _callback_factory(self, sample_rate: float):
        # Every voice's footsteps too (kinds 4 voice + leg, corob.media.sonify.footstep_kind): a duet's robots.
        waves = {BEAT: click(sample_rate), **{k: waveform(sample_rate, k) for k in range(4 * VOICES)}}
        longest = max(w.size for w in waves.values())
        tail = np.zeros(longest, dtype=np.float32)
        state = {"n": 0}

        def callback(outdata, frames, time_info, status):
            n = state["n"]
            state["n"] = n + frames
            buf = np.zeros(frames + longest, dtype=np.float32)
            buf[:longest] = tail
            clock = self._clock
            if clock is not None and clock.update(time_info, n, status):
                t_block = clock.session_time(n)  # when this block's first sample is heard
                lead = t_block - (time.perf_counter() - clock.t0)
                self.lead_s = lead if self.lead_s is None else max(0.99 * self.lead_s, lead)
                t_end = t_block + frames / sample_rate
                with self._lock:
                    i = bisect.bisect_left(self._pending, (t_end - self.delay_s, -2))
                    due, self._pending = self._pending[:i], self._pending[i:]
                picked = time.perf_counter()
                for t, kind, queued in due:
                    at = t + self.delay_s
                    k = int(round((at - t_block) * sample_rate))
                    if k < 0:
                        self.late += 1
                        k = 0
                    w = waves[kind]
                    buf[k:k + w.size] += w
                    self.played += 1
                    if len(self.lags_s) < 100_000:
                        self.lags_s.append(t_block + k / sample_rate - t)
                        self.pickups_s.append(picked - queued)
            tail[:] = buf[frames:frames + longest]
            outdata[:] = np.clip(buf[:frames], -1.0, 1.0)[:, None]

        return callback
