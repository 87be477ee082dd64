"""The tempo map: at which tempos does the robot fall into step, at what n:m, and how fast.

A person tapping or playing music picks the tempo, not the robot, so a preset is only as good
as the share of tempos it locks to.  :func:`tempo_map` sweeps stimulus periods embodied, each
run exactly as the filter evaluation runs one (:func:`corob.sim.evaluate.stimulated_run`: 40 s at
I_DC 0.5, every 4th beat skipped, run i of a tempo seeded seed + 3i, + 1, + 2), so a tempo at
ratio r gives the numbers ``evaluate_filter(..., ratios=(r,), repeats=R)`` gives, and the same
seeds give the same map.

Per tempo, over the repeats (medians):

* **locked**: upright (H >= 0.75, :func:`corob.measures.analysis.is_upright`), keeping at least half its free swing (swing ratio >= 0.5)
  and Q >= 0.9 (the gait's period a multiple of half the beat period to within about 1 %);
* **n:m**: n gait cycles per m beats, read from the steps themselves: with every 4th beat
  skipped the forcing repeats every 4 beats, and a locked gait's steps repeat with it
  (:func:`gait_lock`);
* **beats to lock**: from the first impulse until the gait period, averaged over that
  pattern, stays within one CPG step of the lock period for the rest of the run (the median
  over the four limbs), in beats.

Two ranges: ratios of the natural period T0 (0.5-2.0, 19 log-spaced) and beats per minute
(60-200 in steps of 10, 15 tempos: what people play).  Coverage is the share locked.

The **person** column (``person=True``, the BPM tempos): the same runs with a person's beat
instead of the machine's, ``metronome:BPM:jitter0.05,wander0.05`` (:data:`corob.model.metronome.PERSON`:
every beat moved by 5 % of the period, the tempo wandering by 5 %, no beat skipped), seeded as the
jitter of run i.  A person's beat has no one period for Q to compare with, so the verdict is the
phase lock's (:func:`corob.measures.analysis.beat_lock`, docs/model.md §14): upright, keeping half its
free swing, locked at the end and in step for 90 % of the second half's steps (a person's beat slips
now and then; a robot back in step within beats is locked to it); beats to lock are from the first
beat to the first locked window.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from fractions import Fraction

import numpy as np

from corob import fingerprint, units
from corob.errors import UserError
from corob.measures import analysis
from corob.measures.analysis import MIN_SWING_RATIO
from corob.seeds import run_seeds

__all__ = ["Tempo", "TempoPoint", "TempoMap", "lock_run", "person_beats", "person_verdict", "person_run", "ratio_tempos", "bpm_tempos", "parse_ratio_range",
           "parse_bpm_range", "GaitLock", "gait_lock", "tempo_map", "preset_tempo_map", "plot_tempo_map", "MIN_Q",
           "PERSON_MIN_SHARE", "PERSON_WHAT",
           "RATIO_RANGE", "BPM_RANGE", "coverage_record", "AfterTheBeats",
           "after_the_beats"]

#: "Locked": Q at least this (the gait's period within ~1 % of a multiple of half the beat period).
MIN_Q = 0.9
#: The person column's beat, in words.
PERSON_WHAT = "5 % jitter, the tempo wandering by 5 %"
#: The person column's "locked": in step for at least this share of the second half's steps, and at the end.
PERSON_MIN_SHARE = 0.9
#: The default ranges: (lowest, highest, number) log-spaced ratios of T0; (lowest, highest, step) BPM.
RATIO_RANGE = (0.5, 2.0, 19)
BPM_RANGE = (60.0, 200.0, 10.0)


@dataclass(frozen=True)
class Tempo:
    """One stimulus tempo: its range (``"ratio"`` or ``"bpm"``), the value asked, the delivered period."""

    range: str
    value: float
    period_steps: int

    @property
    def period_s(self) -> float:
        return units.steps_to_s(self.period_steps)


def ratio_tempos(t0_s: float, lo: float = RATIO_RANGE[0], hi: float = RATIO_RANGE[1],
                 n: int = RATIO_RANGE[2]) -> tuple[Tempo, ...]:
    """``n`` log-spaced ratios lo..hi of the natural period ``t0_s``, delivered in whole CPG steps."""
    if not t0_s > 0:
        raise UserError(f"t0_s (the natural period in s) must be positive, got {t0_s!r}")
    vals = np.geomspace(lo, hi, n) if n > 1 else np.array([lo])
    return tuple(Tempo("ratio", float(r), units.period_steps(float(r) * t0_s)) for r in vals)


def bpm_tempos(lo: float = BPM_RANGE[0], hi: float = BPM_RANGE[1], step: float = BPM_RANGE[2]) -> tuple[Tempo, ...]:
    """Beats per minute lo, lo + step, .. <= hi, delivered in whole CPG steps."""
    vals = np.arange(lo, hi + 1e-9 * max(1.0, hi), step)
    return tuple(Tempo("bpm", float(b), units.period_steps(60.0 / float(b))) for b in vals)


def _triple(text: str, option: str, what: str) -> tuple[float, float, float]:
    try:
        a, b, c = (float(x) for x in text.split(":"))
    except ValueError:
        raise UserError(f"{option} must be LOW:HIGH:{what}, e.g. {option} "
                         f"{'0.5:2.0:19' if what == 'COUNT' else '60:200:10'}, got {text!r}") from None
    return a, b, c


def parse_ratio_range(text: str) -> tuple[float, float, int]:
    """``"0.5:2.0:19"`` -> (0.5, 2.0, 19): 19 log-spaced ratios from 0.5 to 2.0 x T0."""
    lo, hi, n = _triple(text, "--ratios", "COUNT")
    if not (0 < lo <= hi) or n != int(n) or n < 1:
        raise UserError(f"--ratios needs 0 < LOW <= HIGH and a whole COUNT >= 1, got {text!r}")
    return lo, hi, int(n)


def parse_bpm_range(text: str) -> tuple[float, float, float]:
    """``"60:200:10"`` -> (60, 200, 10): 60, 70, .., 200 beats per minute."""
    lo, hi, step = _triple(text, "--bpm", "STEP")
    if not (0 < lo <= hi) or not step > 0 or 60.0 / lo > 30 or 60.0 / hi < 2 * units.STEP_S:
        raise UserError(f"--bpm needs 2 <= LOW <= HIGH <= 3600 and STEP > 0, got {text!r}")
    return lo, hi, step


def _pattern_steps(onsets: np.ndarray) -> tuple[int, int]:
    """(beat period, period of the whole pattern) in steps: the smallest shift mapping the onsets onto themselves.

    Every 4th beat skipped makes the forcing repeat every 4 beats, not every beat; a gait
    locked to it repeats with that pattern.
    """
    d = np.diff(onsets)
    beat = int(np.median(d / np.maximum(np.round(d / d.min()), 1)))
    have = set(onsets.tolist())
    half = onsets[onsets.size // 2:]
    for j in range(1, 9):
        shifted = half + j * beat
        shifted = shifted[shifted <= onsets[-1]]
        if shifted.size and all(int(x) in have for x in shifted):
            return beat, j * beat
    return beat, beat


@dataclass(frozen=True)
class GaitLock:
    """How a stimulated gait locks to the beats (see :func:`gait_lock`)."""

    n: int  #: gait cycles ...
    m: int  #: ... per m beats (0:0: the steps do not repeat with the beats)
    lock_s: float  #: the locked gait period (mean over the pattern), s; 0 when not locked
    beats: float  #: beats from the first impulse until it settled; nan when never


def _limb_lock(ev: np.ndarray, pattern_s: float, t_end: float):
    """(events per pattern q, pattern multiple j, settle time) of one limb's events; q = 0 when they do not repeat."""
    tail = ev[ev >= ev[0] + 0.6 * (t_end - ev[0])] if ev.size else ev
    for j in (1, 2, 3, 4):
        span = j * pattern_s
        best = None
        for q in range(1, 65):
            if tail.size <= q:
                break
            dev = np.abs(ev[q:] - ev[:-q] - span)
            tail_dev = dev[ev[:-q] >= tail[0]]
            if tail_dev.size and np.median(tail_dev) <= 2 * units.STEP_S + 1e-9:
                best = (q, dev)
                break
        if best is None:
            continue
        q, dev = best
        # Settled: from the first event after which the gait's period, averaged over the pattern,
        # stays within one CPG step of the lock (|(e_k+q - e_k) - span| / q <= one step).
        bad = np.flatnonzero(dev / q > units.STEP_S + 1e-9)
        if bad.size == 0:
            return q, j, float(ev[0])
        last = int(bad[-1])
        return q, j, (math.nan if last + 1 >= dev.size else float(ev[last + 1]))
    return 0, 0, math.nan


def gait_lock(u, train) -> GaitLock:
    """n:m, lock period and beats to lock of a stimulated run: ``u`` (steps, 4, 3), ``train`` (steps,).

    The beats' pattern (every 4th skipped: it repeats every 4 beats) sets the forcing period
    L.  Per limb, the gait events (:func:`corob.measures.analysis.event_times` of Re z_i from the first
    impulse on) are locked when, over the last 40 % of the run, q events span j L (j = 1..4) to
    within two CPG steps; then q : beats per L, reduced, is its n:m, and it settled at the
    first event after which the gait period averaged over the pattern stays within one CPG
    step of the lock j L / q.  The map takes the n:m most limbs show and the median settle time
    over the four limbs (a limb not locked counts as never), in beats from the first impulse.
    """
    x = np.asarray(train)
    on = np.flatnonzero(x > 0)
    if on.size < 3:
        return GaitLock(0, 0, 0.0, math.nan)
    beat, pattern = _pattern_steps(on)
    first = int(on[0])
    t_first = first * units.STEP_S
    u = np.asarray(u)
    t_end = (u.shape[0] - 1) * units.STEP_S
    re = analysis.limb_signal(u[first:]).real
    locks = []
    for i in range(4):
        ev = analysis.event_times(re[:, i], t0_s=t_first)
        locks.append(_limb_lock(ev, units.steps_to_s(pattern), t_end))
    qs = [(q, j) for q, j, _ in locks if q]
    if not qs:
        return GaitLock(0, 0, 0.0, math.nan)
    q, j = max(set(qs), key=qs.count)
    f = Fraction(q, j * pattern // beat)
    lock_s = units.steps_to_s(j * pattern) / q
    t = np.sort([t if (qq, jj) == (q, j) and math.isfinite(t) else np.inf for qq, jj, t in locks])
    med = 0.5 * (t[1] + t[2])
    beats = float((med - t_first) / units.steps_to_s(beat)) if math.isfinite(med) else math.nan
    return GaitLock(f.numerator, f.denominator, lock_s, max(beats, 0.0) if math.isfinite(beats) else beats)


@dataclass(frozen=True)
class TempoPoint:
    """The map at one tempo: medians over the repeats, and each run's Q, H and beats to lock."""

    range: str
    value: float
    period_s: float
    ratio: float  #: delivered period / T0
    locked: bool
    n: int
    m: int
    q: float
    swing_ratio: float
    height: float
    t_out_s: float
    lock_beats: float | None  #: median over the locked runs; None when not locked or never settled
    q_runs: tuple = ()
    height_runs: tuple = ()
    lock_beats_runs: tuple = ()
    time_scale: float | None = None  #: the adaptive mode's c at the end (median), None without it
    person_locked: bool | None = None  #: locked to a person's beat (most runs), None when not measured
    person_lock_beats: float | None = None  #: median over those runs of beats from the first beat to the first lock
    person_deaf_locked: bool | None = None  #: the control: the same robot deaf, judged on the same beats

    @property
    def nm(self) -> str:
        return f"{self.n}:{self.m}" if self.n else "-"


@dataclass(frozen=True)
class TempoMap:
    """A preset's (or genome pair's) tempo map: every :class:`TempoPoint`, and how it was run."""

    name: str
    body: str
    t0_s: float
    free_swing: float
    seed: int
    repeats: int
    adaptive: dict | None
    points: tuple = field(repr=False)

    def range_points(self, rng: str) -> tuple:
        return tuple(p for p in self.points if p.range == rng)

    def coverage(self, rng: str) -> float | None:
        """Share of the range's tempos locked (None when the map has none of that range)."""
        pts = self.range_points(rng)
        return float(np.mean([p.locked for p in pts])) if pts else None

    def median_lock_beats(self, rng: str | None = None) -> float | None:
        """Median beats to lock over the locked tempos (of one range, or all); None when none settled."""
        pts = self.points if rng is None else self.range_points(rng)
        v = [p.lock_beats for p in pts if p.locked and p.lock_beats is not None]
        return float(np.median(v)) if v else None

    def person_coverage(self, deaf: bool = False) -> float | None:
        """Share of the BPM tempos locked to a person's beat (``deaf``: by the deaf control); None when
        the column was not measured."""
        pts = [p for p in self.range_points("bpm") if p.person_locked is not None]
        return float(np.mean([p.person_deaf_locked if deaf else p.person_locked for p in pts])) if pts else None

    def mean_q(self) -> float:
        return float(np.mean([p.q for p in self.points])) if self.points else 0.0

    @classmethod
    def from_record(cls, preset) -> "TempoMap":
        """The map a preset recorded (:func:`coverage_record`), without re-running it (runs' lock times are not kept)."""
        rec = preset.tempo
        if not rec:
            raise UserError(f"preset {preset.name} has no recorded tempo map (corob presets --record-tempo {preset.name})")
        pts = []
        for t in rec["tempos"]:
            n, m = (int(x) for x in t["nm"].split(":")) if t["nm"] != "-" else (0, 0)
            pts.append(TempoPoint(range=t["range"], value=t["value"], period_s=units.steps_to_s(t["period_steps"]),
                                  ratio=units.steps_to_s(t["period_steps"]) / preset.t0_s, locked=t["locked"], n=n,
                                  m=m, q=t["Q"], swing_ratio=t["swing_ratio"], height=t["H"], t_out_s=0.0,
                                  lock_beats=t["lock_beats"], q_runs=tuple(t["Q_runs"]),
                                  height_runs=tuple(t.get("H_runs", ())), person_locked=t.get("person_locked"),
                                  person_lock_beats=t.get("person_lock_beats"),
                                  person_deaf_locked=t.get("person_deaf_locked")))
        return cls(name=preset.name, body=preset.body, t0_s=preset.t0_s, free_swing=0.0, seed=rec["seed"],
                   repeats=rec["repeats"], adaptive=rec["adaptive"], points=tuple(pts))

    def as_dict(self) -> dict:
        d = asdict(self)
        d["coverage"] = {r: self.coverage(r) for r in ("ratio", "bpm")}
        d["median_lock_beats"] = {r: self.median_lock_beats(r) for r in ("ratio", "bpm")}
        d["person_coverage"] = self.person_coverage()
        d["person_deaf_coverage"] = self.person_coverage(deaf=True)
        return d


def _nan_none(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def lock_run(cpg, filter, body, onsets, *, frames: int, seed: int, adaptive=None, deaf: bool = False):
    """``(rollout, lock)``: a run at I_DC 0.5 hearing ``onsets`` (s), seeded ``seed`` (the filter seed + 1),
    and since when it is locked to them (:func:`corob.measures.analysis.beat_lock`).  ``deaf``: the control,
    the same robot hearing nothing (its run does not depend on the beats), judged on the same beats."""
    from corob.model.stimulus import onsets_to_train
    from corob.sim.evaluate import constant_schedule, rollout

    on = np.asarray(onsets, dtype=float)
    train = None if deaf else onsets_to_train(on, frames * units.STEPS_PER_DECISION)
    r = rollout(cpg, body, constant_schedule(0.5, 0.0, frames), seed=seed, filter=filter, stimulus=train,
                adaptive=None if deaf else adaptive)
    return r, analysis.beat_lock(analysis.lock_events(r.u), on)


def person_beats(bpm: float, seed: int, duration_s: float) -> np.ndarray:
    """A person's beats at ``bpm`` (:data:`corob.model.metronome.PERSON`) in [0, ``duration_s``), seeded."""
    from corob.model.metronome import PERSON, BeatSchedule, parse_metronome

    return np.asarray(BeatSchedule(parse_metronome(f"metronome:{bpm:g}:{PERSON}"), seed).until(duration_s))


def person_verdict(r, lock, onsets, free_swing: float, duration_s: float) -> tuple[bool, float | None]:
    """The person column's verdict on one run (module docstring): (locked, beats to the first lock or None)."""
    if r.unstable is not None or len(onsets) < 3:
        return False, None
    h = float(np.mean(r.height_m) / r.height_norm_m)
    sw = analysis.swing_ratio(analysis.leg_swing(r.u), free_swing)
    # In step at the end and for most of the second half: a person's beat slips now and then, and
    # the robot that falls back into step within a few beats is locked to it.
    ok = (analysis.is_upright(h) and sw >= MIN_SWING_RATIO and lock.locked
          and lock.locked_share(0.5 * duration_s) >= PERSON_MIN_SHARE)
    first = lock.first_locked_s
    return ok, (lock.beats_between(float(onsets[0]), first) if ok and first is not None else None)


def person_run(cpg, filter, body, bpm: float, free_swing: float, *, seed: int, adaptive=None,
               frames: int = 400, deaf: bool = False) -> tuple[bool, float | None]:
    """One run of the person column at ``bpm`` (see the module docstring): (locked, beats to the first
    lock or None).  ``deaf``: the control, the same robot hearing nothing, judged on the same beats."""
    s = run_seeds(seed)
    duration = frames * units.DECISION_S
    on = person_beats(bpm, s.jitter, duration)
    r, lock = lock_run(cpg, filter, body, on, frames=frames, seed=s.cpg, adaptive=adaptive, deaf=deaf)
    return person_verdict(r, lock, on, free_swing, duration)


def tempo_map(cpg, filter, body="normal", *, tempos=None, t0_s: float | None = None, seed: int = 111,
              repeats: int = 3, adaptive=None, name: str = "", frames: int = 400, person: bool = False) -> TempoMap:
    """Sweep ``tempos`` (default: both ranges) embodied and score each as the filter evaluation does.

    ``t0_s``: the natural period (default: measured, :func:`corob.sim.evaluate.natural_gait`);
    ``adaptive``: the play mode's :class:`corob.model.adaptive.AdaptiveTimeScale`, or None.  Run i
    of every tempo is seeded seed + 3i (CPG), + 1 (filter), + 2 (jitter, none here; the person's).
    ``person``: also the person column at the BPM tempos (module docstring).
    """
    from corob.sim.body import Body
    from corob.sim.evaluate import natural_gait, sigma0, stimulated_run

    if filter is None:
        raise UserError("a tempo map needs a filter: only a filter hears the beats")
    if repeats < 1:
        raise UserError(f"repeats must be >= 1, got {repeats}")
    b = body if isinstance(body, Body) else Body(body)
    t0, free = natural_gait(cpg, b, seed=seed)
    if t0_s is not None:
        t0 = t0_s
    if not t0 > 0:
        raise UserError("this CPG has no natural period on this body: no tempo to compare with")
    tempos = (ratio_tempos(t0) + bpm_tempos()) if tempos is None else tuple(tempos)
    s0 = sigma0(cpg, filter, seed=seed)
    points = []
    deaf_runs = {}  # the person column's controls, run i
    duration = frames * units.DECISION_S
    for tp in tempos:
        ratio = tp.period_s / t0
        runs = []
        for i in range(repeats):
            fr, r, train = stimulated_run(cpg, filter, b, tp.period_steps, ratio, t0, s0, seed=run_seeds(seed, i).cpg,
                                          frames=frames, adaptive=adaptive)
            sw = analysis.swing_ratio(fr.swing, free)
            ok = fr.unstable is None and analysis.is_upright(fr.height) and sw >= MIN_SWING_RATIO and fr.q >= MIN_Q
            gl = gait_lock(r.u, train[:r.u.shape[0]]) if fr.unstable is None else GaitLock(0, 0, 0.0, math.nan)
            n, m, beats = gl.n, gl.m, (gl.beats if ok else math.nan)
            scale = None if r.time_scale is None or not r.time_scale.size else float(r.time_scale[-1])
            runs.append((fr, sw, ok, n, m, beats, scale))
        med = lambda xs: float(np.median(xs))  # noqa: E731
        q, h, sw = med([x[0].q for x in runs]), med([x[0].height for x in runs]), med([x[1] for x in runs])
        locked = analysis.is_upright(h) and sw >= MIN_SWING_RATIO and q >= MIN_Q
        nms = [(x[3], x[4]) for x in runs if x[3]]
        n, m = max(set(nms), key=nms.count) if nms else (0, 0)
        lb = [x[5] for x in runs if x[2] and math.isfinite(x[5])]
        scales = [x[6] for x in runs if x[6] is not None]
        p_locked = p_beats = p_deaf = None
        if person and tp.range == "bpm":
            pr = [person_run(cpg, filter, b, tp.value, free, seed=run_seeds(seed, i).cpg, adaptive=adaptive,
                             frames=frames) for i in range(repeats)]
            p_locked = sum(ok for ok, _ in pr) > repeats / 2
            pb = [x for ok, x in pr if ok and x is not None]
            p_beats = float(np.median(pb)) if p_locked and pb else None
            deaf = []
            for i in range(repeats):
                s = run_seeds(run_seeds(seed, i).cpg)
                on = person_beats(tp.value, s.jitter, duration)
                if i not in deaf_runs:  # it hears nothing: one run serves every tempo
                    deaf_runs[i] = lock_run(cpg, filter, b, on, frames=frames, seed=s.cpg, deaf=True)[0]
                r = deaf_runs[i]
                lock = analysis.beat_lock(analysis.lock_events(r.u), on)
                deaf.append(person_verdict(r, lock, on, free, duration)[0])
            p_deaf = sum(deaf) > repeats / 2
        points.append(TempoPoint(
            range=tp.range, value=tp.value, period_s=tp.period_s, ratio=ratio, locked=locked, n=n, m=m, q=q,
            swing_ratio=sw, height=h, t_out_s=med([x[0].t_out_s for x in runs]),
            lock_beats=float(np.median(lb)) if locked and lb else None,
            q_runs=tuple(x[0].q for x in runs), height_runs=tuple(x[0].height for x in runs),
            lock_beats_runs=tuple(_nan_none(x[5]) for x in runs),
            time_scale=med(scales) if scales else None, person_locked=p_locked, person_lock_beats=p_beats,
            person_deaf_locked=p_deaf))
    return TempoMap(name=name, body=b.morphology.name, t0_s=t0, free_swing=free, seed=seed, repeats=repeats,
                    adaptive=None if adaptive is None else adaptive.to_json(), points=tuple(points))


def preset_tempo_map(preset, *, tempos=None, seed: int | None = None, repeats: int = 3, adaptive="preset",
                     body=None, person: bool = False) -> TempoMap:
    """:func:`tempo_map` of a preset, played as the preset says (its filter and any adaptive mode).

    ``adaptive="preset"`` uses the preset's play mode; None forces the fixed CPG (the filter
    alone), an :class:`~corob.model.adaptive.AdaptiveTimeScale` tries another.  The preset's T0.
    """
    if adaptive == "preset":
        adaptive = preset.adaptive
    seed = preset.provenance.get("seed", 111) if seed is None else seed
    return tempo_map(preset.cpg, preset.filter, body or preset.body, tempos=tempos, t0_s=preset.t0_s, seed=seed,
                     repeats=repeats, adaptive=adaptive, name=preset.name, person=person)


def coverage_record(tmap: TempoMap) -> dict:
    """What a preset records of its tempo map: coverage, median beats to lock, and each tempo's verdict."""
    return {
        "coverage": {r: tmap.coverage(r) for r in ("ratio", "bpm")}
        | ({"person": tmap.person_coverage(), "person_deaf": tmap.person_coverage(deaf=True)}
           if tmap.person_coverage() is not None else {}),
        "median_lock_beats": {r: tmap.median_lock_beats(r) for r in ("ratio", "bpm")},
        "mean_Q": tmap.mean_q(), "seed": tmap.seed, "repeats": tmap.repeats,
        "ranges": {"ratio": list(RATIO_RANGE), "bpm": list(BPM_RANGE)},
        "adaptive": tmap.adaptive,
        # Where it was measured: a chaotic run's verdict holds bit for bit only on the same bits key.
        "measured_on": fingerprint.current(),
        "tempos": [{"range": p.range, "value": p.value, "period_steps": units.period_steps(p.period_s),
                    "locked": p.locked, "nm": p.nm, "Q": p.q, "H": p.height, "swing_ratio": p.swing_ratio,
                    "lock_beats": p.lock_beats, "Q_runs": list(p.q_runs), "H_runs": list(p.height_runs)}
                   | ({"person_locked": p.person_locked, "person_lock_beats": p.person_lock_beats,
                       "person_deaf_locked": p.person_deaf_locked} if p.person_locked is not None else {})
                   for p in tmap.points],
    }


def _nm_colours(maps) -> dict:
    """One colour per n:m locked anywhere in the maps, ordered by gait cycles per beat."""
    import matplotlib

    used = sorted({p.nm for m in maps for p in m.points if p.locked and p.n},
                  key=lambda s: Fraction(*map(int, s.split(":"))))
    cmap = matplotlib.colormaps["tab10" if len(used) <= 10 else "tab20"]
    return {nm: cmap(k % cmap.N) for k, nm in enumerate(used)}


def plot_tempo_map(maps, path, *, title: str | None = None):
    """Draw one or more tempo maps to ``path`` (PNG): per range, Q coloured by n:m (grey: not locked)
    and beats to lock.  ``maps``: a :class:`TempoMap` or a list (e.g. filter alone, adaptive)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    maps = [maps] if isinstance(maps, TempoMap) else list(maps)
    ranges = [r for r in ("ratio", "bpm") if any(m.range_points(r) for m in maps)]
    fig, axes = plt.subplots(2, len(ranges), figsize=(6.2 * len(ranges), 5.6), squeeze=False, sharex="col",
                             gridspec_kw={"height_ratios": [3, 2]})
    markers = ["o", "s", "^", "D"]
    colours = _nm_colours(maps)
    for c, rng in enumerate(ranges):
        top, bot = axes[0, c], axes[1, c]
        for k, tm in enumerate(maps):
            pts = tm.range_points(rng)
            x = np.array([p.value for p in pts])
            lab = "filter alone" if tm.adaptive is None else "adaptive time scale"
            if len({m.name for m in maps}) > 1:
                lab = f"{tm.name} ({lab})"
            cov = tm.coverage(rng)
            mlb = tm.median_lock_beats(rng)
            top.plot(x, [p.q for p in pts], "-", color="0.75", lw=1, zorder=1)
            for p in pts:
                col = colours.get(p.nm, "#333333") if p.locked else "#bbbbbb"
                top.scatter([p.value], [p.q], s=46, marker=markers[k % 4], color=col, edgecolor="k",
                            linewidth=0.5, zorder=3)
                if p.locked and p.lock_beats is not None:
                    bot.scatter([p.value], [p.lock_beats], s=34, marker=markers[k % 4], color=col,
                                edgecolor="k", linewidth=0.5, zorder=3)
                elif not p.locked:
                    bot.scatter([p.value], [0], s=20, marker="x", color="#bbbbbb", zorder=2)
            top.plot([], [], markers[k % 4], color="w", markeredgecolor="k",
                     label=f"{lab}: {cov:.0%} locked, median lock "
                           f"{'-' if mlb is None else f'{mlb:.1f}'} beats")
        top.axhline(MIN_Q, color="k", lw=0.8, ls=":")
        top.set_ylim(-0.03, 1.05)
        top.set_ylabel("Q (median of repeats)")
        top.set_title(("stimulus period / T0" if rng == "ratio" else "beats per minute")
                      + f" ({len(maps[0].range_points(rng))} tempos)")
        bot.set_ylabel("beats to lock")
        bot.set_xlabel("stimulus period / natural period T0" if rng == "ratio" else "tempo, BPM")
        if rng == "ratio":
            top.set_xscale("log")
            ticks = [0.5, 0.63, 0.8, 1.0, 1.25, 1.6, 2.0]
            bot.set_xticks(ticks)
            bot.set_xticklabels([str(t) for t in ticks])
            bot.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        top.legend(loc="best", fontsize=7.5, framealpha=0.85)
        bot.grid(alpha=0.3)
        top.grid(alpha=0.3)
    handles = [plt.Line2D([], [], marker="o", ls="", color=c, markeredgecolor="k", label=nm)
               for nm, c in colours.items()]
    handles.append(plt.Line2D([], [], marker="o", ls="", color="#bbbbbb", markeredgecolor="k", label="not locked"))
    m0 = maps[0]
    fig.suptitle(title or f"{m0.name or 'tempo map'} ({m0.body}, T0 {m0.t0_s:.3f} s, {m0.repeats} run{'s' if m0.repeats > 1 else ''} per tempo)",
                 y=0.99, fontsize=11)
    fig.legend(handles=handles, loc="upper center", ncol=min(len(handles), 10), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.955), title="locked at n:m (n gait cycles per m beats)", title_fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.89))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


@dataclass(frozen=True)
class AfterTheBeats:
    """The gait after the beats stop (Figure 6's "after" segment, see :func:`after_the_beats`)."""

    t0_s: float
    beat_s: float
    lock_s: float  #: the gait period over the last 4 s of beats (median step interval)
    periods_s: tuple  #: the gait period in each second after the last beat (median step interval)
    time_scale: tuple | None  #: the adaptive c at the end of each of those seconds, None without it
    returns_to_own: bool  #: within 10 % of T0 from 4 s after the last beat on (the fixed CPG's rule)
    keeps_tempo: bool  #: within 5 % of the beat-locked period (k T_b / 2 nearest lock_s) for the first 4 s after the last beat (the adaptive rule)
    locked_s: float = 0.0  #: the beat-locked period: the multiple k T_b / 2 of half the beat period nearest lock_s

    def holds_tempo(self, from_s: int = 0, for_s: int = 4) -> bool:
        """Whether the gait stays within 5 % of the beat-locked period in each second from ``from_s`` to
        ``from_s + for_s`` after the last beat (``keeps_tempo`` is from 0)."""
        return _holds(self.periods_s, self.lock_s, self.locked_s, from_s, for_s)


def _holds(periods, lock_s: float, locked_s: float, from_s: int, for_s: int) -> bool:
    w = periods[from_s:from_s + for_s]
    return lock_s > 0 and len(w) == for_s and all(abs(x - locked_s) <= 0.05 * locked_s for x in w)


def _median_interval(events_per_limb, lo, hi) -> float:
    iv = [np.diff(ev[(ev >= lo) & (ev < hi)]) for ev in events_per_limb]
    iv = np.concatenate(iv) if iv else np.zeros(0)
    return float(np.median(iv)) if iv.size else 0.0


def after_the_beats(cpg, filter, body="normal", *, t0_s: float, ratio: float, on_s: float = 8.0,
                    off_s: float = 20.0, total_s: float = 30.0, seed: int = 111, adaptive=None) -> AfterTheBeats:
    """Beats at ``ratio`` x T0 from ``on_s`` to ``off_s`` (every 4th skipped), then none to ``total_s``.

    The issue's rule: the robot keeps its own gait after the beats stop: within 4 s of the
    last beat its period returns to within 10 % of T0 -- or, with the adaptive time scale,
    stays within 5 % of the period it locked at for at least 4 s (the point of the mode).
    Periods are the median interval between the steps of all four limbs in each window.
    """
    from corob.model.stimulus import impulse_train
    from corob.sim.body import Body
    from corob.sim.evaluate import constant_schedule, rollout

    b = body if isinstance(body, Body) else Body(body)
    frames = int(round(total_s / units.DECISION_S))
    n = frames * units.STEPS_PER_DECISION
    p = units.period_steps(ratio * t0_s)
    train = impulse_train(p, n, skip_every=4)
    on, off = int(round(on_s / units.STEP_S)), int(round(off_s / units.STEP_S))
    train[:on] = 0.0
    train[off:] = 0.0
    r = rollout(cpg, b, constant_schedule(0.5, 0.0, frames), seed=seed, filter=filter, stimulus=train,
                filter_seed=seed + 1, adaptive=adaptive)
    if r.unstable is not None:
        raise UserError(f"the body went unstable: {r.unstable}")
    last = float(np.flatnonzero(train)[-1] * units.STEP_S)
    re = analysis.limb_signal(r.u).real
    evs = [analysis.event_times(re[:, i]) for i in range(4)]
    lock = _median_interval(evs, last - 4.0, last)
    secs = int((total_s - last) // 1.0)
    periods = tuple(_median_interval(evs, last + k, last + k + 1.0) for k in range(secs))
    scales = None
    if r.time_scale is not None:
        scales = tuple(float(r.time_scale[min(int(round((last + k + 1.0) / units.DECISION_S)), r.frames) - 1])
                       for k in range(secs))
    own = bool(periods[4:]) and all(abs(x - t0_s) <= 0.1 * t0_s for x in periods[4:])
    # The beat-locked period: the multiple of half the beat period the gait kept under the beats.
    beat = units.steps_to_s(p)
    locked = max(1, round(2 * lock / beat)) * beat / 2
    return AfterTheBeats(t0_s=t0_s, beat_s=beat, lock_s=lock, periods_s=periods, time_scale=scales,
                         returns_to_own=own, keeps_tempo=_holds(periods, lock, locked, 0, 4), locked_s=locked)
