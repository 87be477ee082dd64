"""corob's adaptive time scale: the CPG slowly retunes its own tempo to the beat (not in the paper).

A filter can only pull the CPG's rhythm so far: a Matsuoka oscillator's period is set by its
time constants, and the paper's filters fail at beats a little faster than the robot's own
rhythm (0.63-0.93 x T0 on every preset).  Adaptive-frequency oscillators (Righetti, Buchli and
Ijspeert 2006) learn an input's frequency by letting the phase error drive the oscillator's
own frequency, and keep it after the input stops.  corob does the same with one factor c on
all of the CPG's time constants tau and T (docs/model.md §1.1): the CPG's Euler step becomes dt / c
(:func:`corob.model.cpg._run`'s ``cpg_dt``), so its period scales by about c; the filter keeps its
own time scale.

Each gait event (the leg neuron h(u_A) of one limb crossing its mid level upwards, timed
between CPG steps) is compared with where a gait locked to the beats would have put it: the
event K steps back (K steps spanning about ``window_beats`` beats) would have come K lock
periods P ago, P the multiple k T_b / 2 of half the beat period (k in ``multiples``, periods
the Q score counts as locked) nearest the CPG's own period at c = 1 that the body can walk
(c within ``min_scale``..``max_scale``).  That phase error e = log(t - t_K) - log(K P)
moves c by exp(-gain e / K), so each window's error is corrected once.  The beat period comes
from the onsets, with skipped beats filled in, and a person's tempo step is taken up two beats
after it (docs/model.md §14); when no onset has come for ``hold_beats`` beat
periods the beat is gone and c is kept at the lock period's own scale P / base: the robot walks on
at the beat's tempo. (The feedback factor is dropped then: it made up for the filter's pull on
the CPG, which goes with the beats; kept, the gait drifted 6-12 % off the tempo.)

Everything is causal and per decision (:meth:`TimeScaleAdapter.update`), so the real-time app
and the evaluation run the same code through :class:`corob.sim.robot.Robot`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from corob import units
from corob.errors import UserError

__all__ = ["AdaptiveTimeScale", "BeatPeriod", "TimeScaleAdapter", "lock_period_s", "tempo_starts"]


@dataclass(frozen=True)
class AdaptiveTimeScale:
    """Settings of the adaptive time scale (a preset records them under ``"play": {"adaptive": {...}}``).

    ``gain``: the share of a step's log phase error corrected at that step (0..1);
    ``min_scale``, ``max_scale``: the bounds of c (the CPG's period is about c x T0), what the
    body walks upright at; ``multiples``: the k of the lock periods k T_b / 2 it may steer to
    (1, 2, 4: two gait cycles a beat, one, or one every two beats, a footfall of the trot on
    every beat; 3 would be a 2:3 lock, whose 1.5-beat period the Q score cannot resolve when
    the beat is an odd number of CPG steps);
    ``hold_beats``: beat periods without an onset after which the beat counts as stopped;
    ``limb``: the limb whose leg neuron marks the gait events (0 = LH); ``window_beats``: the
    phase error is taken over the steps of about this many beats (a filter's pulses make single
    steps uneven, and a skipped beat every 4 makes the forcing repeat every 4 beats);
    ``base_period_s``: the gait's own period at c = 1 (a preset records its embodied T0; None:
    measured from the cycles the adapter sees without beats); ``max_correction``: the feedback
    moves c at most this factor either way from the feed-forward lock / base.
    """

    gain: float = 0.25
    min_scale: float = 0.6
    max_scale: float = 2.5
    multiples: tuple = (1, 2, 4)
    prefer: int = 2
    # 0.7 > log 2: one gait cycle a beat (1:1) whenever the body can walk it (c up to max_scale),
    # rather than two, which 0.35 chose for beats 1.7-2.5 x T0: a 0.34 s gait gets a cycle on each
    # beat of a 90-120 bpm song (PLV >= 0.99 on pop grooves), where a 0.233 s trot cannot slow to
    # it (c > 2.5) and takes two.
    prefer_margin: float = 0.7
    hold_beats: float = 2.5
    limb: int = 0
    window_beats: float = 4.0
    base_period_s: float | None = None
    max_correction: float = 1.1

    def __post_init__(self):
        if not 0.0 < self.gain <= 1.0:
            raise UserError(f"adaptive gain must be in (0, 1], got {self.gain!r}")
        if not 0.0 < self.min_scale <= 1.0 <= self.max_scale:
            raise UserError(f"adaptive scale bounds must satisfy 0 < min_scale <= 1 <= max_scale, "
                             f"got {self.min_scale!r}, {self.max_scale!r}")
        m = tuple(self.multiples) if isinstance(self.multiples, (list, tuple)) else ()
        if not m or any(isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 8 for k in m):
            raise UserError(f"adaptive multiples must be a list of whole numbers in 1..8, got {self.multiples!r}")
        object.__setattr__(self, "multiples", m)
        if self.prefer not in m:
            raise UserError(f"adaptive prefer must be one of the multiples {list(m)}, got {self.prefer!r}")
        if not self.prefer_margin >= 0:
            raise UserError(f"adaptive prefer_margin must be >= 0, got {self.prefer_margin!r}")
        if not self.hold_beats >= 1.0:
            raise UserError(f"adaptive hold_beats must be >= 1, got {self.hold_beats!r}")
        if self.limb not in (0, 1, 2, 3):
            raise UserError(f"adaptive limb must be 0..3, got {self.limb!r}")
        if self.base_period_s is not None and not self.base_period_s > 0:
            raise UserError(f"adaptive base_period_s must be positive or null, got {self.base_period_s!r}")
        if not self.max_correction >= 1.0:
            raise UserError(f"adaptive max_correction must be >= 1, got {self.max_correction!r}")
        if not self.window_beats > 0:
            raise UserError(f"adaptive window_beats must be positive, got {self.window_beats!r}")

    def to_json(self) -> dict:
        d = asdict(self)
        d["multiples"] = list(self.multiples)
        return d

    @classmethod
    def from_json(cls, d) -> "AdaptiveTimeScale":
        """From a preset's ``play.adaptive`` object; unknown keys are an error naming the valid ones."""
        if not isinstance(d, dict):
            raise UserError(f"play.adaptive must be an object of settings, got {d!r}")
        names = {f.name for f in fields(cls)}
        bad = sorted(set(d) - names)
        if bad:
            raise UserError(f"unknown adaptive setting {bad[0]!r}; valid: {', '.join(sorted(names))}")
        return cls(**d)

    def adapter(self) -> "TimeScaleAdapter":
        return TimeScaleAdapter(self)


#: A multiple is walked only with this headroom inside the scale bounds, for the feedback to
#: correct the filter's pull: at 103 bpm a 1:1 lock of the default asked for c = 2.49 of 2.5,
#: the feedback hit the bound, and the gait never locked.
_HEADROOM = 1.05
#: The multiple walked now keeps this much head start (in log period) over the others, so a
#: person's beat whose estimate wavers at the border between two does not flip the gait between
#: them every beat (at 102 bpm with 5 % jitter: c between 1.15 and 2.3, and the robot fell).
_KEEP_MARGIN = 0.15


def lock_period_s(beat_period_s: float, base_period_s: float, settings: AdaptiveTimeScale,
                  keep: float | None = None) -> float:
    """The lock period the adapter steers to: k T_b / 2 nearest (in log) the CPG's own period at c = 1.

    Only multiples the body can walk (``min_scale`` .. ``max_scale`` x ``base_period_s``, with
    5 % headroom) are candidates; when none is, the bound nearest to one (the best the body can
    do).  ``keep``: the lock period walked now; its multiple keeps a head start.
    """
    if not (beat_period_s > 0 and base_period_s > 0):
        raise UserError(f"periods must be positive, got beat {beat_period_s!r}, base {base_period_s!r}")
    lo, hi = settings.min_scale * base_period_s, settings.max_scale * base_period_s
    half = beat_period_s / 2
    mult = [k * half for k in settings.multiples]
    exact = [(k, p) for k, p in zip(settings.multiples, mult) if lo * _HEADROOM <= p <= hi / _HEADROOM]
    if exact:
        kept = None if keep is None else round(2 * keep / beat_period_s)

        # Nearest the CPG's own period in log, the preferred multiple (1:1, a trot's footfall
        # pair on every beat) given a head start of prefer_margin.
        def cost(kp):
            k, p = kp
            return (abs(math.log(p / base_period_s)) + (0.0 if k == settings.prefer else settings.prefer_margin)
                    - (_KEEP_MARGIN if k == kept else 0.0))

        return min(exact, key=cost)[1]
    return min((min(max(p, lo), hi) for p in mult), key=lambda c: min(abs(math.log(c / p)) for p in mult))


#: Intervals the beat period is the median of: a person's beat scatters (5 % jitter moved the
#: median of 8 by +-3 %, and the gait with it); a tempo step is caught apart (_STEP_*).
_INTERVALS = 16
#: A new tempo: two intervals in a row at least this far (as a share) from the beat period ...
_STEP_MIN = 0.08
#: ... or this many times the beat's own scatter (robust sd of its intervals), whichever is more ...
_STEP_SIGMAS = 3.0
#: ... that agree with each other to this share.
_STEP_AGREE = 0.1


class BeatPeriod:
    """The beat period as the adapter hears the onsets, one at a time (the adapter's, and the lock
    measure's tempo starts, :func:`tempo_starts`).

    ``period``: None until two onsets have come; ``last``: the latest onset.  When no onset has
    come for twice ``hold_beats`` beat periods the beats stopped, and the next starts a new tempo.
    """

    def __init__(self, hold_beats: float = AdaptiveTimeScale.hold_beats):
        self.hold_beats = hold_beats
        self.period: float | None = None
        self.last: float | None = None
        self._iv: list[float] = []  # intervals since the tempo last changed

    def add(self, t: float) -> int | None:
        """Take the onset at ``t`` s; returns how many onsets back the tempo it belongs to began (0: at
        this one, the first or after the beats stopped; 2: a step taken up now), None when it goes on."""
        iv = self._iv
        if self.last is not None and self.period is not None and t - self.last > 2 * self.hold_beats * self.period:
            iv.clear()  # the beats stopped and started again: a new tempo
            self.period = self.last = None
        began = 0 if self.last is None else None
        if self.last is not None:
            iv.append(t - self.last)
            del iv[:-_INTERVALS]
        self.last = t
        if not iv:
            return began
        before = len(iv)
        self.period = self._beat_period(iv, self.period)
        return 2 if len(iv) == 2 and before > 2 else began

    @staticmethod
    def _beat_period(iv: list, period: float | None) -> float:
        """The beat period from the intervals since the tempo last changed (``iv``, changed in place).

        A skipped beat leaves a gap of a whole number of beat periods: it is divided out.  Two
        intervals in a row that agree with each other but not with the beat are a new tempo
        (a person's step from 100 to 160 bpm, or back): the beat period is theirs at once, two
        beats after the change, where the median of the intervals would take half of them.  How far an interval
        must stray to count grows with the beat's own scatter, so a person's wandering beat is
        not taken for a step.
        """
        d = np.asarray(iv)
        if period is None:
            unit = d.min()
            return float(np.median(d / np.maximum(np.round(d / unit), 1.0)))
        k = np.maximum(np.round(d / period), 1.0)
        dev = d / (k * period) - 1.0
        if d.size >= 2:
            scatter = 1.4826 * float(np.median(np.abs(dev[:-2]))) if d.size > 4 else 0.0
            strays = max(_STEP_MIN, _STEP_SIGMAS * scatter)
            a, b = d[-2], d[-1]
            if abs(b / a - 1.0) <= _STEP_AGREE and min(dev[-2] * np.sign(dev[-1]), abs(dev[-1])) > strays:
                iv[:] = [a, b]
                return float(0.5 * (a + b))
        return float(np.median(d / k))


def tempo_starts(onset_times_s) -> list[int]:
    """The indices of the onsets at which a tempo began, as :class:`BeatPeriod` hears them: the
    first, each after the beats stopped, and the first of a tempo step's intervals."""
    beat = BeatPeriod()
    starts = []
    for i, t in enumerate(np.asarray(onset_times_s, dtype=float).ravel()):
        back = beat.add(float(t))
        if back is not None:
            starts.append(i - back)
    return starts


class TimeScaleAdapter:
    """The causal state of the adaptive time scale: call :meth:`update` once per decision."""

    #: Samples of the leg neuron kept to find its mid level (1.5 s: a slow gait's whole cycle).
    _WINDOW = int(round(1.5 / units.STEP_S))

    def __init__(self, settings: AdaptiveTimeScale):
        self.settings = settings
        self.scale = 1.0
        self._n = 0  # CPG steps seen
        self._x = np.zeros(self._WINDOW)  # ring buffer of h(u_A)
        self._filled = 0
        self._armed = False
        self._events: list[float] = []  # times of the recent gait events, s
        self._last_scale = 1.0  # c over the last gait cycle (its period is about c x base)
        self._beat = BeatPeriod(settings.hold_beats)
        self._bases: list[float] = []
        self._free: list[float] = []  # period / c of cycles run without beats
        self._fb = 1.0  # the feedback factor on top of the feed-forward P / base
        self._since = 0.0
        self._was_active = False
        self.gait_period_s: float | None = None
        self.lock_s: float | None = None

    @property
    def beat_period_s(self) -> float | None:
        """The beat period heard so far (:class:`BeatPeriod`), None before two onsets."""
        return self._beat.period

    @property
    def beats_active(self) -> bool:
        """Whether an onset came within ``hold_beats`` beat periods of the latest step."""
        if self.beat_period_s is None or self._beat.last is None:
            return False
        return self._n * units.STEP_S - self._beat.last <= self.settings.hold_beats * self.beat_period_s

    def _onset(self, t: float) -> None:
        self._beat.add(t)
        if self.beat_period_s is not None:
            self._retarget(t)

    def _base_s(self) -> float | None:
        """The CPG's own period at c = 1: the median of period / c over recent free cycles (else any)."""
        if self.settings.base_period_s is not None:
            return self.settings.base_period_s
        src = self._free or self._bases
        return float(np.median(src)) if src else None

    def _retarget(self, t: float) -> None:
        """Steer to the lock period of the current beat: jump c to P / base at once (feed-forward)."""
        base = self._base_s()
        if base is None or self.beat_period_s is None:
            return
        s = self.settings
        lock = lock_period_s(self.beat_period_s, base, s, keep=self.lock_s)
        if self.lock_s is None or abs(math.log(lock / self.lock_s)) > 0.02:
            self.lock_s = lock
            self._since = t  # the phase error counts only steps taken at this target
        self.scale = min(max(self.lock_s / base * self._fb, s.min_scale), s.max_scale)

    def _event(self, t: float) -> None:
        ev = self._events
        if ev:
            tg = t - ev[-1]
            self.gait_period_s = tg
            # The CPG's own period at c = 1 from the recent cycles (medians: one cycle the filter
            # pulls hard must not move the lock the adapter steers to); free cycles preferred.
            self._bases.append(tg / self._last_scale)
            del self._bases[:-8]
            if not self.beats_active:
                self._free.append(tg / self._last_scale)
                del self._free[:-8]
            elif tg > 0:
                s = self.settings
                self._retarget(t)
                # Locked, the step K steps back would have come K lock periods ago; the phase
                # error is how far off it did, over ~window_beats beats (K steps at this target),
                # and each step corrects 1/K of it (feedback on top of the feed-forward jump).
                k = max(1, int(round(s.window_beats * self.beat_period_s / self.lock_s)))
                k = min(k, sum(1 for e in ev if e >= self._since))
                if k >= 1:
                    err = math.log((t - ev[-k]) / (k * self.lock_s))
                    self._fb = min(max(self._fb * math.exp(-s.gain * err / k), 1 / s.max_correction),
                                   s.max_correction)
                    self._retarget(t)
        ev.append(t)
        del ev[:-64]
        self._last_scale = self.scale

    def update(self, u_trace, stimulus=None) -> float:
        """Take one decision's CPG trace and impulses; returns c for the next decision.

        ``u_trace``: (steps, 12, 1) or (steps, 12), u after each CPG step (kernel rows
        3 * limb + neuron); ``stimulus``: None or the (steps,) / (steps, 1) impulses it heard.
        """
        u = np.asarray(u_trace)
        steps = u.shape[0]
        x_new = np.maximum(u[:, 3 * self.settings.limb, ...].reshape(steps), 0.0)
        stim = None if stimulus is None else np.asarray(stimulus).reshape(-1)
        dt = units.STEP_S
        for j in range(steps):
            g = self._n + j  # global sample index: sample g sits at g * dt (corob.measures.analysis's clock)
            if stim is not None and stim[j] > 0:
                self._onset(g * dt)
            x = x_new[j]
            prev = self._x[(g - 1) % self._WINDOW] if self._filled else x
            self._x[g % self._WINDOW] = x
            self._filled = min(self._filled + 1, self._WINDOW)
            if self._filled < 24:
                continue
            w = self._x[:self._filled]
            hi, lo = w.max(), w.min()
            span = hi - lo
            if span <= 1e-9:
                continue
            mid = lo + 0.5 * span
            if x < lo + 0.25 * span:
                self._armed = True
            elif self._armed and prev < mid <= x:
                self._armed = False
                self._event((g - 1 + (mid - prev) / (x - prev)) * dt)
        self._n += steps
        active = self.beats_active
        if self._was_active and not active:
            self._hold()
        self._was_active = active
        return self.scale

    def _hold(self) -> None:
        """The beats stopped: keep the lock period's own scale, without the feedback that answered the filter's pull."""
        self._fb = 1.0
        self._retarget(self._n * units.STEP_S)
