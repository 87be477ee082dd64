"""The metronome: beat schedules from ``metronome:BPM[:PATTERN]``, a machine's beat or a person's.

The one place the syntax is parsed and the beats are placed: ``corob play``'s metronome (which
sounds them) and the tempo map's "person" column
(:mod:`corob.sim.tempo`) read the same schedule.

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
from dataclasses import dataclass

import numpy as np

from corob.checks import is_number
from corob.errors import UserError

__all__ = ["MetronomeSpec", "parse_metronome", "BeatSchedule", "BPM_RANGE", "JITTER_MAX", "JITTER_CLIP",
           "WANDER_BEATS", "PERSON"]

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
            if not is_number(v) or not BPM_RANGE[0] <= v <= BPM_RANGE[1]:
                raise UserError(f"{name} must be in [{BPM_RANGE[0]:g}, {BPM_RANGE[1]:g}] beats per minute, got {v!r}")
        if isinstance(self.skip_every, bool) or not isinstance(self.skip_every, int) \
                or self.skip_every < 0 or self.skip_every == 1:
            raise UserError(f"skip_every must be 0 (none) or an integer >= 2, got {self.skip_every!r}")
        if self.pattern is not None and (not isinstance(self.pattern, str) or not self.pattern
                                         or set(self.pattern) - {"x", "."} or "x" not in self.pattern):
            raise UserError(f"pattern must be x (sounding) and . (silent) with at least one x, got {self.pattern!r}")
        if not is_number(self.jitter_frac) or not 0 <= self.jitter_frac <= JITTER_MAX:
            raise UserError(f"jitter_frac must be in [0, {JITTER_MAX:g}], got {self.jitter_frac!r}")
        if (self.ramp_to_bpm is None) != (self.ramp_s is None):
            raise UserError(f"ramp_to_bpm and ramp_s go together, got {self.ramp_to_bpm!r} and {self.ramp_s!r}")
        if self.ramp_s is not None and (not is_number(self.ramp_s) or self.ramp_s <= 0):
            raise UserError(f"ramp_s must be a positive number of seconds, got {self.ramp_s!r}")
        if (self.step_to_bpm is None) != (self.step_at_s is None):
            raise UserError(f"step_to_bpm and step_at_s go together, got {self.step_to_bpm!r} and {self.step_at_s!r}")
        if self.step_at_s is not None and (not is_number(self.step_at_s) or self.step_at_s < 0):
            raise UserError(f"step_at_s must be a number of seconds >= 0, got {self.step_at_s!r}")
        if self.step_at_s is not None and self.ramp_s is not None and self.step_at_s < self.ramp_s:
            raise UserError(f"a tempo step must come after the ramp ends ({self.ramp_s:g} s), got {self.step_at_s:g} s")
        if not is_number(self.wander) or not 0 <= self.wander <= JITTER_MAX:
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


def _pair(text, item, sep, form, what_a, what_b):
    """The two numbers of a ``NAMEa<sep>b`` item (ramp, step), each named in its own error."""
    a, found, b = item[4:].partition(sep)
    if not found:
        raise _bad(text, f"{item!r}: {item[:4]} needs {form}")
    return _number(text, a, f"{item!r}: {what_a}"), _number(text, b, f"{item!r}: {what_b}")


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
            kw["ramp_to_bpm"], kw["ramp_s"] = _pair(text, item, "/", "a target tempo and a duration, "
                                                    "rampBPM/SECONDS (e.g. ramp140/20)",
                                                    "the ramp's target BPM", "the ramp's duration in seconds")
        elif item.startswith("step"):
            key = "step"
            kw["step_to_bpm"], kw["step_at_s"] = _pair(text, item, "@", "a tempo and a time, stepBPM@SECONDS "
                                                       "(e.g. step160@10)",
                                                       "the new tempo in BPM", "the time of the step in seconds")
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


class BeatSchedule:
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


#: A person tapping or playing (the tempo map's "person" column): each beat moved by 5 % of the
#: period, and the tempo wandering by 5 % over about 8 beats.
PERSON = "jitter0.05,wander0.05"
