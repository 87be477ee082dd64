"""A metronome onset source: exact beat schedules from ``metronome:BPM[:PATTERN]``.

Syntax (``--input``), items of PATTERN separated by ``,`` or ``+``, each at most once:

==================  ==========================================================================
``metronome:120``   120 beats per minute, every beat sounding
``skipN``           every N-th beat silent counting from the first: positions 0, N, 2N, ...
                    removed, as the paper's stimulus (``corob.model.stimulus.impulse_train``); N >= 2
``x.xx``            an explicit cycle of beats, ``x`` sounding and ``.`` silent, repeated
``jitterF``         each beat moved by N(0, F x period) seconds, F in [0, 0.25], seeded, the
                    move clipped to 0.45 period so beats never swap
``rampB/S``         the tempo glides linearly from BPM to B beats per minute over S seconds,
                    then stays at B (beats fall where the integrated tempo crosses a whole beat)
``stepB@T``         a sudden tempo change: from T seconds on the tempo is B beats per minute
                    (the next beat falls where the new tempo's count reaches it)
``wanderF``         the tempo wanders slowly as a person's does: each beat period is scaled
                    by exp(w), w a seeded random walk pulled back to 0 (sd F, F in [0, 0.25],
                    correlated over about 8 beats)
``polyN:M``         N:M polyrhythm: BPM is the tempo of the N side (the robot's steps; the app
                    passes 60 / natural period) and the metronome sounds the M side: M evenly
                    spaced beats in every cycle of N steps, so the beat period is (60 / BPM) N / M
==================  ==========================================================================

A person tapping: ``metronome:100:jitter0.05,wander0.05``; a tempo step: ``metronome:100:step160@10``.
Example: ``metronome:100:poly2:3,skip4`` plays 150 beats per minute (3 beats per 2 steps of a
robot stepping at 100 per minute) with every 4th beat silent.  BPM and a ramp's target lie in
[20, 400]; N and M in [1, 16].  Silent beats still count as beats (for skip, pattern and
jitter draws), so removing beats never shifts the others.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from corob.errors import UserError

__all__ = ["MetronomeSpec", "parse_metronome", "Metronome", "click"]

BPM_RANGE = (20.0, 400.0)
POLY_MAX = 16
JITTER_MAX = 0.25
#: Jitter displacements are clipped to this fraction of the period, so beats never swap order.
JITTER_CLIP = 0.45
_ITEMS = ("skipN (N >= 2), a pattern of x and . (e.g. x.xx), jitterF (0 <= F <= 0.25), rampBPM/SECONDS, "
          "stepBPM@SECONDS, wanderF (0 <= F <= 0.25), polyN:M")
#: Beats over which a wandering tempo's random walk forgets where it was.
WANDER_BEATS = 8.0
_FORM = "metronome:BPM[:PATTERN]"


@dataclass(frozen=True)
class MetronomeSpec:
    """A metronome, validated here (the one place): see the module docstring for the meaning.

    ``bpm``: starting tempo (of the steps, under ``poly``); ``skip_every``: 0 for none;
    ``pattern``: ``x``/``.`` cycle or None; ``jitter_frac``: sd of the beat displacement as a
    fraction of the local beat period; ``ramp_to_bpm``/``ramp_s``: both None or both set;
    ``poly``: (steps, beats) or None; ``step_to_bpm``/``step_at_s``: both None or both set;
    ``wander``: sd of the tempo's slow random walk (log of the period).
    """

    bpm: float
    skip_every: int = 0
    pattern: str | None = None
    jitter_frac: float = 0.0
    ramp_to_bpm: float | None = None
    ramp_s: float | None = None
    poly: tuple[int, int] | None = None
    step_to_bpm: float | None = None
    step_at_s: float | None = None
    wander: float = 0.0

    def __post_init__(self):
        for name in ("bpm",) + (("ramp_to_bpm",) if self.ramp_to_bpm is not None else ()) \
                + (("step_to_bpm",) if self.step_to_bpm is not None else ()):
            v = getattr(self, name)
            if not _is_number(v) or not BPM_RANGE[0] <= v <= BPM_RANGE[1]:
                raise UserError(f"{name} must be in [{BPM_RANGE[0]:g}, {BPM_RANGE[1]:g}] beats per minute, got {v!r}")
        if isinstance(self.skip_every, bool) or not isinstance(self.skip_every, int) \
                or self.skip_every < 0 or self.skip_every == 1:
            raise UserError(f"skip_every must be 0 (none) or an integer >= 2, got {self.skip_every!r}")
        if self.pattern is not None and (not isinstance(self.pattern, str) or not self.pattern
                                         or set(self.pattern) - {"x", "."} or "x" not in self.pattern):
            raise UserError(f"pattern must be x (sounding) and . (silent) with at least one x, got {self.pattern!r}")
        if not _is_number(self.jitter_frac) or not 0 <= self.jitter_frac <= JITTER_MAX:
            raise UserError(f"jitter_frac must be in [0, {JITTER_MAX:g}], got {self.jitter_frac!r}")
        if (self.ramp_to_bpm is None) != (self.ramp_s is None):
            raise UserError(f"ramp_to_bpm and ramp_s go together, got {self.ramp_to_bpm!r} and {self.ramp_s!r}")
        if self.ramp_s is not None and (not _is_number(self.ramp_s) or self.ramp_s <= 0):
            raise UserError(f"ramp_s must be a positive number of seconds, got {self.ramp_s!r}")
        if (self.step_to_bpm is None) != (self.step_at_s is None):
            raise UserError(f"step_to_bpm and step_at_s go together, got {self.step_to_bpm!r} and {self.step_at_s!r}")
        if self.step_at_s is not None and (not _is_number(self.step_at_s) or self.step_at_s < 0):
            raise UserError(f"step_at_s must be a number of seconds >= 0, got {self.step_at_s!r}")
        if self.step_at_s is not None and self.ramp_s is not None and self.step_at_s < self.ramp_s:
            raise UserError(f"a tempo step must come after the ramp ends ({self.ramp_s:g} s), got {self.step_at_s:g} s")
        if not _is_number(self.wander) or not 0 <= self.wander <= JITTER_MAX:
            raise UserError(f"wander must be in [0, {JITTER_MAX:g}], got {self.wander!r}")
        if self.poly is not None:
            ok = isinstance(self.poly, tuple) and len(self.poly) == 2 and all(
                isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= POLY_MAX for v in self.poly)
            if not ok:
                raise UserError(f"poly must be (steps, beats), integers in [1, {POLY_MAX}], got {self.poly!r}")

    @property
    def beats_per_step(self) -> float:
        """Beats per period of the BPM tempo: M / N under ``polyN:M``, else 1."""
        return self.poly[1] / self.poly[0] if self.poly else 1.0

    @property
    def period_s(self) -> float:
        """The beat period at time 0, in seconds."""
        return 60.0 / (self.bpm * self.beats_per_step)

    def items(self) -> list[str]:
        """The PATTERN items in canonical form, e.g. ``['skip4', 'jitter0.02']``."""
        items = []
        if self.poly:
            items.append(f"poly{self.poly[0]}:{self.poly[1]}")
        if self.ramp_to_bpm is not None:
            items.append(f"ramp{self.ramp_to_bpm:g}/{self.ramp_s:g}")
        if self.skip_every:
            items.append(f"skip{self.skip_every}")
        if self.pattern:
            items.append(self.pattern)
        if self.step_to_bpm is not None:
            items.append(f"step{self.step_to_bpm:g}@{self.step_at_s:g}")
        if self.jitter_frac:
            items.append(f"jitter{self.jitter_frac:g}")
        if self.wander:
            items.append(f"wander{self.wander:g}")
        return items

    def __str__(self) -> str:
        items = self.items()
        return f"metronome:{self.bpm:g}" + (":" + ",".join(items) if items else "")


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _bad(text, what) -> ValueError:
    return ValueError(f"{text!r}: {what}; the form is {_FORM}, PATTERN items (comma-separated): {_ITEMS}")


def _number(text, s, what):
    try:
        v = float(s)
    except ValueError:
        raise _bad(text, f"{what} must be a number, got {s!r}") from None
    if not math.isfinite(v):
        raise _bad(text, f"{what} must be finite, got {s!r}")
    return v


def parse_metronome(text: str) -> MetronomeSpec:
    """``metronome:BPM[:PATTERN]`` to a :class:`MetronomeSpec`; a one-line ValueError that names
    the bad part and the valid forms otherwise."""
    if not isinstance(text, str):
        raise UserError(f"a metronome is given as a string {_FORM}, got {text!r}")
    head, _, rest = text.strip().partition(":")
    if head != "metronome":
        raise _bad(text, "must start with 'metronome:'")
    bpm_s, _, pattern = rest.partition(":")
    if not bpm_s:
        raise _bad(text, "the tempo BPM is missing")
    kw: dict = {"bpm": _number(text, bpm_s, "BPM")}
    items = [p.strip() for p in pattern.replace("+", ",").split(",")] if pattern else []
    seen = set()
    for item in items:
        if not item:
            raise _bad(text, "empty PATTERN item")
        if item.startswith("skip"):
            key, s = "skip", item[4:]
            if not s.isdigit() or int(s) < 2:
                raise _bad(text, f"{item!r}: skip needs a whole number >= 2 (e.g. skip4)")
            kw["skip_every"] = int(s)
        elif item.startswith("jitter"):
            key = "jitter"
            kw["jitter_frac"] = _number(text, item[6:], f"{item!r}: jitter's fraction of the period")
        elif item.startswith("ramp"):
            key = "ramp"
            to, slash, dur = item[4:].partition("/")
            if not slash:
                raise _bad(text, f"{item!r}: ramp needs a target tempo and a duration, "
                                 "rampBPM/SECONDS (e.g. ramp140/20)")
            kw["ramp_to_bpm"] = _number(text, to, f"{item!r}: the ramp's target BPM")
            kw["ramp_s"] = _number(text, dur, f"{item!r}: the ramp's duration in seconds")
        elif item.startswith("step"):
            key = "step"
            to, at, when = item[4:].partition("@")
            if not at:
                raise _bad(text, f"{item!r}: step needs a tempo and a time, stepBPM@SECONDS (e.g. step160@10)")
            kw["step_to_bpm"] = _number(text, to, f"{item!r}: the new tempo in BPM")
            kw["step_at_s"] = _number(text, when, f"{item!r}: the time of the step in seconds")
        elif item.startswith("wander"):
            key = "wander"
            kw["wander"] = _number(text, item[6:], f"{item!r}: wander's sd of the tempo")
        elif item.startswith("poly"):
            key = "poly"
            n, colon, m = item[4:].partition(":")
            if not (colon and n.isdigit() and m.isdigit()):
                raise _bad(text, f"{item!r}: poly needs two whole numbers, polyN:M (e.g. poly2:3)")
            kw["poly"] = (int(n), int(m))
        elif set(item) <= {"x", "."}:
            key = "pattern"
            kw["pattern"] = item
        else:
            raise _bad(text, f"unknown PATTERN item {item!r}")
        if key in seen:
            raise _bad(text, f"{key} is given twice")
        seen.add(key)
    try:
        return MetronomeSpec(**kw)
    except ValueError as e:
        raise _bad(text, str(e)) from None


class _Schedule:
    """Beat times from 0 s, identical however they are consumed (one jitter draw per beat)."""

    def __init__(self, spec: MetronomeSpec, seed):
        self.spec = spec
        self._rng = np.random.default_rng(seed)
        # The wander's own stream: adding it leaves every jitter draw where it was.
        self._wander_rng = np.random.default_rng([0 if seed is None else int(seed), 1])
        self._w = 0.0  # the wander's log period scale for the beat under way
        self._t = 0.0  # the wandered time of beat self._k
        self._k = 0
        self._pending: list[float] = []  # drawn, sounding, not yet released; sorted

    def _beats_at(self, t: float) -> float:
        """How many beats the tempo before any step has counted by ``t`` s."""
        s = self.spec
        f0 = s.bpm * s.beats_per_step / 60.0
        if s.ramp_to_bpm is None:
            return f0 * t
        f1 = s.ramp_to_bpm * s.beats_per_step / 60.0
        d = s.ramp_s
        if t >= d:
            return (f0 + f1) / 2.0 * d + f1 * (t - d)
        return f0 * t + (f1 - f0) / (2.0 * d) * t * t

    def nominal(self, k: int) -> float:
        """The time (s) at which the integrated tempo reaches beat k, before jitter and wander."""
        s = self.spec
        if s.step_to_bpm is not None:
            before = self._beats_at(s.step_at_s)
            if k >= before:
                return s.step_at_s + (k - before) * 60.0 / (s.step_to_bpm * s.beats_per_step)
        return self._unstepped(k)

    def _unstepped(self, k: int) -> float:
        s = self.spec
        f0 = s.bpm * s.beats_per_step / 60.0  # beats per second
        if s.ramp_to_bpm is None:
            return k / f0
        f1 = s.ramp_to_bpm * s.beats_per_step / 60.0
        d = s.ramp_s
        beats_in_ramp = (f0 + f1) / 2.0 * d
        if k >= beats_in_ramp:
            return d + (k - beats_in_ramp) / f1
        a = (f1 - f0) / (2.0 * d)  # phase(t) = f0 t + a t^2 during the ramp
        if abs(a) < 1e-12:
            return k / f0
        # The root written without cancellation for small a.
        return 2.0 * k / (f0 + math.sqrt(f0 * f0 + 4.0 * a * k))

    def until(self, t_end: float) -> list[float]:
        """The sounding beats not yet returned whose times are before ``t_end``, sorted."""
        s = self.spec
        a = math.exp(-1.0 / WANDER_BEATS)
        while True:
            k = self._k
            t = self._t if s.wander else self.nominal(k)
            t_next = t + (self.nominal(k + 1) - self.nominal(k)) * math.exp(self._w)
            # A beat moves by less than half its period, so once a nominal time minus that
            # margin passes t_end, no later beat can fall before t_end.
            if t - 0.5 * (t_next - t) >= t_end:
                break
            self._k += 1
            if s.wander:
                self._t = t_next
                self._w = a * self._w + math.sqrt(1 - a * a) * s.wander * float(self._wander_rng.standard_normal())
            z = self._rng.standard_normal()  # drawn for silent beats too: skips move nothing
            t += float(np.clip(z * s.jitter_frac, -JITTER_CLIP, JITTER_CLIP)) * (t_next - t)
            sounding = not (s.skip_every and k % s.skip_every == 0)
            if s.pattern:
                sounding = sounding and s.pattern[k % len(s.pattern)] == "x"
            if sounding and t >= 0:  # a first beat jittered before 0 is dropped, as corob.model.stimulus does
                self._pending.append(t)
        self._pending.sort()
        i = int(np.searchsorted(self._pending, t_end, side="left"))
        out, self._pending = self._pending[:i], self._pending[i:]
        return out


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
        if not _is_number(lead_in_s) or lead_in_s < 0:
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
        self._live: _Schedule | None = None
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
        if not _is_number(duration_s) or duration_s < 0:
            raise UserError(f"duration_s must be a number of seconds >= 0, got {duration_s!r}")
        return np.asarray(_Schedule(self.spec, self.seed).until(float(duration_s)), dtype=np.float64)

    def offline_stream(self):
        """The exact schedule of :meth:`offline`, generated as it is read: ``until(t_end)`` gives the
        sounding beats not yet returned before ``t_end``, so a long run holds a few beats, not all."""
        return _Schedule(self.spec, self.seed)

    def start(self, t0: float) -> None:
        self.stop()
        self._t0 = float(t0)
        self._started_s = time.perf_counter() - self._t0
        self.start_s = None
        with self._lock:
            self._live = _Schedule(self.spec, self.seed)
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
        sched = _Schedule(self.spec, self.seed)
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
