"""A metronome onset source: :mod:`corob.model.metronome`'s beat schedules, clicked on the session clock.

The syntax (``--input metronome:BPM[:PATTERN]``) and the beats' placement are the core's
(:func:`corob.model.metronome.parse_metronome`, :class:`~corob.model.metronome.BeatSchedule`);
here they are played live, audible or silent, on the session clock.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from corob.checks import is_number
from corob.errors import UserError
from corob.model.metronome import BeatSchedule, MetronomeSpec, parse_metronome

__all__ = ["MetronomeSpec", "parse_metronome", "Metronome", "click"]


def click(sample_rate: float, duration_s: float = 0.012) -> np.ndarray:
    """A short woodblock-like click, shape (n,), float32, peak 0.5: a 2.5 kHz tone with a
    1.5 ms decay over a little noise, broadband enough for a spectral-flux detector."""
    n = max(1, int(round(duration_s * sample_rate)))
    t = np.arange(n) / sample_rate
    env = np.exp(-t / 0.0015)
    noise = np.random.default_rng(0).standard_normal(n)
    x = (np.sin(2 * np.pi * 2500.0 * t) + 0.3 * noise) * env
    return (0.5 * x / np.abs(x).max()).astype(np.float32)


class Metronome:
    """An :class:`~app.onsets.OnsetSource` that plays a :class:`MetronomeSpec`.

    ``offline(d)`` is the exact schedule in [0, d).  Live, beat times are ``start_s +
    schedule`` on the session clock and ``poll()`` returns the beats whose time has come, at
    their scheduled times.  Silent, ``start_s`` is the session time of ``start()`` plus
    ``lead_in_s``.  ``audible``: clicks through the output device (None: the default) when
    there is one; the clicks are placed by the output's settled DAC stamps, and ``start_s``
    is fixed once they have settled (about 0.6 s on PulseAudio) plus ``lead_in_s``, so every
    beat is heard at its time.  ``audio_status`` says what happened.
    """

    latency_s = 0.0
    #: The metronome makes no sound of its own in a session: the session's sound clicks its beats.
    needs_clicks = True
    #: Give up on a silent output after this long and keep time by the clock instead.
    OUTPUT_TIMEOUT_S = 5.0
    OUTPUT_BLOCK = 256

    def __init__(self, spec: MetronomeSpec, seed=0, *, audible: bool = False, lead_in_s: float = 0.1,
                 device=None):
        if not isinstance(spec, MetronomeSpec):
            raise UserError(f"spec must be a MetronomeSpec (see parse_metronome), got {spec!r}")
        if not is_number(lead_in_s) or lead_in_s < 0:
            raise UserError(f"lead_in_s must be a number of seconds >= 0, got {lead_in_s!r}")
        self.spec = spec
        self.seed = seed
        self.audible = bool(audible)
        self.lead_in_s = float(lead_in_s)
        self.device = device
        self.name = " ".join([f"metronome {spec.bpm:g} bpm"] + spec.items())
        # A ramp, a step or a wander has no one period: the live scores then estimate it from the beats.
        steady = spec.ramp_to_bpm is None and spec.step_to_bpm is None and not spec.wander
        self.period_hint_s = spec.period_s if steady else None
        self._lock = threading.Lock()
        self._live: BeatSchedule | None = None
        self._stream = None
        self._clock = None
        self._t0 = 0.0
        self.start_s: float | None = None
        self.unsounded = 0  # beats whose click could not be placed in time
        self.audio_status = "off (audible=False)" if not self.audible else "not started"

    @property
    def output_glitches(self) -> int:
        """Output underflows and timing jumps so far (clicks may then be lost or late)."""
        return self._clock.glitches if self._clock is not None else 0

    def offline(self, duration_s: float) -> np.ndarray:
        """The sounding beat times in [0, duration_s), shape (n,), seconds."""
        if not is_number(duration_s) or duration_s < 0:
            raise UserError(f"duration_s must be a number of seconds >= 0, got {duration_s!r}")
        return np.asarray(BeatSchedule(self.spec, self.seed).until(float(duration_s)), dtype=np.float64)

    def offline_stream(self):
        """The exact schedule of :meth:`offline`, generated as it is read: ``until(t_end)`` gives the
        sounding beats not yet returned before ``t_end``, so a long run holds a few beats, not all."""
        return BeatSchedule(self.spec, self.seed)

    def start(self, t0: float) -> None:
        self.stop()
        self._t0 = float(t0)
        self._started_s = time.perf_counter() - self._t0
        self.start_s = None
        with self._lock:
            self._live = BeatSchedule(self.spec, self.seed)
        if not (self.audible and self._open_output()):
            self.start_s = self._started_s + self.lead_in_s

    def poll(self) -> list[float]:
        if self._live is None:
            return []
        now = time.perf_counter() - self._t0
        if self._clock is not None:
            self._clock.refresh()
        if self.start_s is None:
            if now - self._started_s > self.OUTPUT_TIMEOUT_S:
                self._close_output()
                self.audio_status = "silent: the audio output never started playing"
                self.start_s = now + self.lead_in_s
            return []
        with self._lock:
            return [self.start_s + t for t in self._live.until(now - self.start_s)]

    def stop(self) -> None:
        self._close_output()
        self._live = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()

    # -- the audible click -------------------------------------------------------------------

    def _close_output(self) -> None:
        from .audio import close_stream

        stream, self._stream = self._stream, None
        close_stream(stream)

    def _open_output(self) -> bool:
        from .audio import start_output

        out = start_output(self._callback_factory, self._t0, device=self.device, blocksize=self.OUTPUT_BLOCK,
                           attach=lambda clock: setattr(self, "_clock", clock))
        self._stream, self._clock = out.stream, out.clock
        if out.stream is None:  # silent, but the beats still come, by the clock
            self.audio_status = out.status
            return False
        self.audio_status = f"clicking on {out.name} at {out.sample_rate:g} Hz"
        return True

    def _callback_factory(self, sample_rate: float):
        """The output callback: each block gets the clicks of the beats that fall in it."""
        wave = click(sample_rate)
        sched = BeatSchedule(self.spec, self.seed)
        tail = np.zeros(wave.size, dtype=np.float32)  # click samples that run past the block
        state = {"n": 0, "tail": 0}

        def callback(outdata, frames, time_info, status):
            n = state["n"]
            state["n"] = n + frames
            buf = np.zeros(frames + wave.size, dtype=np.float32)
            buf[:state["tail"]] = tail[:state["tail"]]
            clock = self._clock
            if clock is not None and clock.update(time_info, n, status):
                if self.start_s is None:
                    self.start_s = clock.session_time(n + frames) + self.lead_in_s
                # Schedule time (s after start_s) of the block's first sample at the speaker.
                t_block = clock.session_time(n) - self.start_s
                for t in sched.until(t_block + frames / sample_rate):
                    i = int(round((t - t_block) * sample_rate))
                    if i < 0:
                        self.unsounded += 1  # due before this block reaches the speaker
                        continue
                    buf[i:i + wave.size] += wave
            state["tail"] = wave.size
            tail[:] = buf[frames:frames + wave.size]
            outdata[:] = buf[:frames, None]

        return callback
