"""Robots that hear each other's footsteps: N robots stepped together, each foot touchdown an
impulse for the others' filters, and the measures of how their gaits lock.

The paper ends with this as future work: CPGs that entrain to one another through the rhythm
they produce.  Here each robot is a :class:`corob.sim.robot.Robot` on its own
:class:`corob.sim.body.Body`, and every decision:

1. each robot's filter gets the impulses of the footsteps it heard (and of a person's taps, if
   any), at the CPG steps they fall in;
2. each robot runs its 0.1 s decision, the :class:`~corob.sim.body.StepRecorder` noting the feet
   after every physics step (5 ms);
3. the footsteps (:class:`corob.sim.body.Footsteps`: a landing after ``MIN_AIR_S`` in the air) of the
   counted feet (:class:`Coupling`, ``feet``) become onsets for the
   robots that hear this one, ``DECISION_S + delay_s`` after they happened.

Latency, stated: a touchdown in decision j is known only once decision j has been computed,
and every robot's decision j is computed from impulses fixed before it ran, so the earliest a
hearer can react is decision j + 1.  Rather than bunching every touchdown of decision j onto the
first CPG step of j + 1 (a jitter of up to 0.1 s, a third of a gait cycle), each one is heard
exactly one decision later, at the same place in the next decision's 12 steps: a constant
latency of ``DECISION_S`` = 0.1 s, plus ``delay_s`` (sound travelling, ``--delay-ms``).  So the
heard onset of a touchdown at time t sits at t + 0.1 s + delay_s, mapped to its CPG step as a
tap is (``floor(t / STEP_S)``); it can never be late.

Why N separate models stepped in lockstep rather than one MuJoCo model holding N robots: the
robots do not touch (robot geoms collide only with the floor), so one model would add nothing
physical, while separate bodies keep every robot exactly the :class:`Robot` and :class:`Body`
that were evolved and scored (same index arrays, same solver problem, same results to the
bit as a solo run with the same impulses), and the cost is the same (the physics is per robot
either way).  The picture is composed afterwards: :class:`Scene` builds one display-only model
holding N copies side by side (an ``MjSpec`` composition with prefixed names) and maps each
robot's ``qpos`` into it; it is never stepped.

Measures (:func:`pair_locking`, :func:`scores`): each robot's gait events are the peaks of the
step difference of its LH leg signal, one per gait cycle (:func:`corob.measures.analysis.event_times`, as
:func:`corob.measures.analysis.limb_locking` uses them); the n:m locking index of robot a's events
against robot b's (:func:`corob.measures.analysis.nm_locking`, b's events as the "stimulus") and the PLV
of a's events in b's cycle (:func:`corob.measures.analysis.phase_locking_value`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from corob import units
from corob.errors import UserError
from corob.measures import analysis
from corob.sim.body import LIMBS, Footsteps, StepRecorder, build_mjcf

__all__ = [
    "TOPOLOGIES",
    "FEET",
    "Coupling",
    "hearing",
    "Ensemble",
    "EnsembleFrame",
    "DuetRun",
    "run",
    "gait_events",
    "gait_period_s",
    "adaptive_robots",
    "ensemble_robots",
    "pair_locking",
    "PairLock",
    "DuetScores",
    "scores",
    "locking_over_time",
    "cycles_to_lock",
    "Scene",
    "LATENCY_S",
]

#: How robots hear each other: every robot every other one, or each its two neighbours on a ring.
TOPOLOGIES = ("all", "ring")
#: Which touchdowns are heard: every foot, or one named foot (one impulse per gait cycle).
FEET = ("all",) + LIMBS
#: The coupling's own latency: a touchdown is heard one decision after it happened (see above).
LATENCY_S = units.DECISION_S


@dataclass(frozen=True)
class Coupling:
    """How the robots hear each other.

    ``strength``: the height of a heard footstep's impulse (1 = a tap's; 0.5 by default: at 0.7 and
    above the pair m1/m3 slips more often, measured over five seeds); ``delay_s``: added to
    the one-decision latency (:data:`LATENCY_S`); ``topology``: one of :data:`TOPOLOGIES`;
    ``feet``: one of :data:`FEET`; ``deaf``: indices of robots that hear no other robot (a
    leader); ``coupled``: False makes every robot deaf to the others (a person is still heard);
    ``refractory_s``: a robot hears at most one footstep per this interval, later ones merging
    into the first (a person's taps are not thinned).  Two robots are not affected by it (one foot's steps come 0.23 s or
    more apart), but a robot hearing several others out of step would otherwise get several impulses
    a cycle and speed up (measured, m1, m3, m1, m3 on a ring at strength 0.5, from three sets of
    starting phases: weakest pair's nm_index 0.10-0.71 without it, 0.95-0.97 with 0.2 s).  All-to-all
    groups stay hard: four m3s lock from some starting phases (0.93, 0.99) and not from others (0.10).
    """

    strength: float = 0.5
    delay_s: float = 0.0
    topology: str = "all"
    feet: str = "LH"
    deaf: tuple = ()
    coupled: bool = True
    refractory_s: float = 0.2

    def __post_init__(self):
        for name in ("strength", "delay_s", "refractory_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not math.isfinite(v):
                raise UserError(f"Coupling.{name} must be a finite number, got {v!r}")
        if not 0.0 <= self.strength <= 10.0:
            raise UserError(f"Coupling.strength must be in [0, 10] (1 = a tap's impulse), got {self.strength!r}")
        if not 0.0 <= self.delay_s <= 2.0:
            raise UserError(f"Coupling.delay_s must be in [0, 2] s, got {self.delay_s!r}")
        if not 0.0 <= self.refractory_s <= 2.0:
            raise UserError(f"Coupling.refractory_s must be in [0, 2] s, got {self.refractory_s!r}")
        if self.topology not in TOPOLOGIES:
            raise UserError(f"Coupling.topology must be one of {', '.join(TOPOLOGIES)}; got {self.topology!r}")
        if self.feet not in FEET:
            raise UserError(f"Coupling.feet must be one of {', '.join(FEET)}; got {self.feet!r}")
        deaf = tuple(self.deaf)
        if any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0 for i in deaf):
            raise UserError(f"Coupling.deaf must hold robot indices >= 0, got {self.deaf!r}")
        object.__setattr__(self, "deaf", tuple(sorted(set(int(i) for i in deaf))))

    @property
    def foot_mask(self) -> np.ndarray:
        """(4,) bool, CPG order: the feet whose touchdowns are heard."""
        if self.feet == "all":
            return np.ones(4, dtype=bool)
        return np.array([name == self.feet for name in LIMBS])


def hearing(n: int, coupling: Coupling) -> np.ndarray:
    """Who hears whom: ``(n, n)`` bool, ``[i, j]`` True when robot i hears robot j's footsteps.

    ``all``: everyone everyone else; ``ring``: i hears i - 1 and i + 1 (mod n; for n = 2 the two
    are the same robot).  Nobody hears itself; deaf robots hear nobody; uncoupled, nobody hears.
    """
    if n < 1:
        raise UserError(f"an ensemble needs at least one robot, got {n}")
    bad = [i for i in coupling.deaf if i >= n]
    if bad:
        raise UserError(f"deaf robot {bad[0]} does not exist; there are {n} robots (0..{n - 1})")
    h = np.zeros((n, n), dtype=bool)
    if not coupling.coupled:
        return h
    if coupling.topology == "all":
        h[:] = True
    else:
        for i in range(n):
            h[i, (i - 1) % n] = h[i, (i + 1) % n] = True
    np.fill_diagonal(h, False)
    h[list(coupling.deaf), :] = False
    return h


class _Heard:
    """Onsets (s, session clock) with their heights, waiting for their CPG steps.

    ``refractory_s``: an onset within this long after the last one taken is not heard (it merges
    with it), so a robot hearing several others out of step hears at most one beat per interval."""

    def __init__(self, refractory_s: float = 0.0):
        self.times: list[float] = []
        self.heights: list[float] = []
        self.refractory_s = refractory_s
        self.last = -math.inf

    def push(self, t: float, height: float) -> None:
        self.times.append(t)
        self.heights.append(height)

    def take(self, frame: int, out: np.ndarray) -> list[float]:
        """Raise ``out`` (12,) to the impulses of decision ``frame`` (max with what it holds, as a
        tap: one impulse per step); returns the onset times used.  None can be late (latency >= one decision)."""
        spd = units.STEPS_PER_DECISION
        first = frame * spd
        used, keep_t, keep_h = [], [], []
        for t, hgt in sorted(zip(self.times, self.heights)):
            k = int(math.floor(t / units.STEP_S + 1e-9)) - first
            if k < spd:
                if t - self.last < self.refractory_s - 1e-12:
                    continue
                self.last = t
                k = max(k, 0)
                out[k] = max(out[k], hgt)
                used.append(t)
            else:
                keep_t.append(t)
                keep_h.append(hgt)
        self.times, self.heights = keep_t, keep_h
        return used


@dataclass
class EnsembleFrame:
    """One decision of every robot.  Robots index the first axis."""

    frame: int
    t_s: float  #: session time at the decision's start
    stim: np.ndarray  #: (n, 12) the impulses each robot's filter got
    u: np.ndarray  #: (n, 12, 4, 3) CPG states after each step
    touchdowns: list  #: per robot, ``(t_s, leg)`` foot touchdowns in this decision (every foot)
    heard: list  #: per robot, the onset times (s) that became its impulses this decision
    qpos_steps: list | None = None  #: per robot (substeps, nq) qpos after each physics step, if recorded
    upright: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))  #: (n,) bool, sound and standing


class Ensemble:
    """N robots that hear each other's footsteps, stepped one decision at a time.

    ``robots``: :class:`~corob.sim.robot.Robot` each on its own :class:`~corob.sim.body.Body` (a body
    shared by two robots is refused: they would step one MjData twice).  Call :meth:`reset`,
    then :meth:`frame` per decision.
    """

    def __init__(self, robots, coupling: Coupling = Coupling(), *, record_steps: bool = False, time_scales=None,
                 couple_from_s: float = 0.0):
        self.robots = list(robots)
        # The robots are deaf to each other before this session time (then hear as ``coupling`` says):
        # a film or a lesson shows them out of step first.
        self.couple_from_s = float(couple_from_s)
        if not (math.isfinite(self.couple_from_s) and self.couple_from_s >= 0.0):
            raise UserError(f"couple_from_s must be a time >= 0 s, got {couple_from_s!r}")
        # A fixed CPG time scale c per robot (its period about c x T0, docs/model.md 1.1): one champion
        # at another natural period, for maps over the period ratio.  An adaptive robot retunes its own.
        self.time_scales = None if time_scales is None else [float(c) for c in time_scales]
        if self.time_scales is not None and (len(self.time_scales) != len(self.robots)
                                             or not all(0.3 <= c <= 3.0 for c in self.time_scales)):
            raise UserError(f"time_scales must give one number in [0.3, 3] per robot, got {time_scales!r}")
        if len({id(r.body) for r in self.robots}) != len(self.robots):
            raise UserError("every robot of an ensemble needs its own Body")
        self.coupling = coupling
        self.hears = hearing(len(self.robots), coupling)
        self.record_steps = record_steps
        self._rec = [StepRecorder(r.body) for r in self.robots]
        self._heard = [_Heard(coupling.refractory_s) for _ in self.robots]
        self._tr_u = [np.empty((units.STEPS_PER_DECISION, 12, 1)) for _ in self.robots]
        self._mask = coupling.foot_mask
        # What counts as a footstep: corob.sim.body's one rule (a landing after MIN_AIR_S in the air), as
        # the window and the sound count them.
        self._steps = [Footsteps(r.body.timestep_s) for r in self.robots]
        self.frame_index = 0

    @property
    def n(self) -> int:
        return len(self.robots)

    def reset(self, seeds, *, i_dc: float = 0.5, theta_c: float = 0.0) -> None:
        """Seed and burn in every robot (``seeds``: one int per robot: different starting phases)."""
        seeds = list(seeds)
        if len(seeds) != self.n:
            raise UserError(f"give one seed per robot: {self.n} robots, {len(seeds)} seeds")
        for k, (r, s) in enumerate(zip(self.robots, seeds)):
            r.reset(int(s), burn_in_i_dc=i_dc, theta_c=theta_c)
            if self.time_scales is not None and r.adaptive is None:
                r.time_scale = self.time_scales[k]
        for fs, r in zip(self._steps, self.robots):
            fs.reset(r.body.foot_contacts())
        self._heard = [_Heard(self.coupling.refractory_s) for _ in self.robots]
        self.frame_index = 0

    def frame(self, i_dc: float, theta_c: float, external=None) -> EnsembleFrame:
        """Run one decision of every robot.

        ``external``: None, or impulses every robot hears besides the others' footsteps (a
        person's taps, a metronome): shape (12,) for all, or (n, 12) per robot.
        """
        spd = units.STEPS_PER_DECISION
        j = self.frame_index
        t_frame = j * units.DECISION_S
        n = self.n
        stim = np.zeros((n, spd))
        if external is not None:
            stim[:] = np.broadcast_to(np.asarray(external, dtype=float), (n, spd))
        heard = [self._heard[i].take(j, stim[i]) for i in range(n)]
        u = np.empty((n, spd, 4, 3))
        steps_at, qpos, upright = [], [], np.zeros(n, dtype=bool)
        for i, robot in enumerate(self.robots):
            rec = self._rec[i]
            rec.clear()
            robot.frame(i_dc, theta_c, stim[i] if robot.has_filter else None, tr_u=self._tr_u[i],
                        observer=rec, observe_every=1)
            k, leg = self._steps[i].update(rec.contacts[:rec.n])
            dt = robot.body.timestep_s
            steps_at.append([(t_frame + float(s) * dt, int(g)) for s, g in zip(k, leg)])
            u[i] = self._tr_u[i][:, :, 0].reshape(spd, 4, 3)
            if self.record_steps:
                qpos.append(rec.qpos[:rec.n].copy())
            upright[i] = robot.numerically_sound()
        c = self.coupling
        later = LATENCY_S + c.delay_s
        for j_src in range(n if t_frame >= self.couple_from_s - 1e-9 else 0):
            heard_by = np.flatnonzero(self.hears[:, j_src])
            if not heard_by.size:
                continue
            for t, leg in steps_at[j_src]:
                if self._mask[leg]:
                    for i in heard_by:
                        self._heard[i].push(t + later, c.strength)
        self.frame_index = j + 1
        return EnsembleFrame(frame=j, t_s=t_frame, stim=stim, u=u, touchdowns=steps_at, heard=heard,
                             qpos_steps=qpos if self.record_steps else None, upright=upright)


@dataclass
class DuetRun:
    """A whole headless run: ``u`` (n, steps, 4, 3), ``stim`` (n, steps), per robot the
    touchdowns ``(t_s, leg)`` and the heard onset times; ``upright`` (n,) bool: sound to the end."""

    u: np.ndarray
    stim: np.ndarray
    touchdowns: list
    heard: list
    upright: np.ndarray
    duration_s: float


def run(robots, duration_s: float, *, coupling: Coupling = Coupling(), seeds=None, i_dc: float = 0.5,
        theta_c: float = 0.0, external=None, on_frame=None, time_scales=None, couple_from_s: float = 0.0) -> DuetRun:
    """Run an :class:`Ensemble` headless for ``duration_s`` s and keep everything measured.

    ``seeds``: one per robot (default 111, 112, ...); ``external``: None or a callable
    ``frame -> (12,) impulses`` every robot hears; ``on_frame(EnsembleFrame)`` after each decision;
    ``time_scales``, ``couple_from_s``: see :class:`Ensemble`.
    """
    robots = list(robots)
    ens = Ensemble(robots, coupling, time_scales=time_scales, couple_from_s=couple_from_s)
    ens.reset(seeds if seeds is not None else [111 + i for i in range(len(robots))], i_dc=i_dc, theta_c=theta_c)
    frames = int(round(duration_s / units.DECISION_S))
    if frames < 1:
        raise UserError(f"duration_s must be at least one decision ({units.DECISION_S} s), got {duration_s!r}")
    spd = units.STEPS_PER_DECISION
    n = ens.n
    u = np.empty((n, frames * spd, 4, 3))
    stim = np.empty((n, frames * spd))
    tds = [[] for _ in range(n)]
    heard = [[] for _ in range(n)]
    upright = np.ones(n, dtype=bool)
    for j in range(frames):
        fr = ens.frame(i_dc, theta_c, None if external is None else external(j))
        u[:, j * spd:(j + 1) * spd] = fr.u
        stim[:, j * spd:(j + 1) * spd] = fr.stim
        for i in range(n):
            tds[i].extend(fr.touchdowns[i])
            heard[i].extend(fr.heard[i])
        upright &= fr.upright
        if on_frame is not None:
            on_frame(fr)
    return DuetRun(u=u, stim=stim, touchdowns=tds, heard=heard, upright=upright, duration_s=frames * units.DECISION_S)


def adaptive_robots(natural_periods_s, which="auto", hears=None) -> tuple:
    """Which robots retune their CPG's time scale to what they hear (:mod:`corob.model.adaptive`).

    ``which``: ``"auto"`` (every robot that hears a robot with a longer natural period: the
    faster ones slow down to meet the slower; ``hears`` is :func:`hearing`'s matrix, None: all
    hear all), ``"none"``, ``"all"``, or an iterable of robot indices.  Why auto is the default: a filter pulls its CPG to slower beats
    far more easily than to faster ones (every preset's filter fails at beats a little faster
    than its own rhythm, :mod:`corob.model.adaptive`), so two fixed CPGs with natural periods 0.233 and
    0.333 s never lock (measured over 40 s, second half: nm_index mostly 0.1-0.3, at most 0.72, at
    every coupling 0.5-1.5 and delay 0-0.16 s, one foot or all four); with the faster one adapting
    they lock 1:1 (nm_index 0.95-1.0 over six seeds at coupling 0.5).  Both adapting chase each
    other and do not lock.
    """
    periods = [float(p) if p else 0.0 for p in natural_periods_s]
    n = len(periods)
    if isinstance(which, str):
        if which == "none":
            return ()
        if which == "all":
            return tuple(range(n))
        if which == "auto":
            h = np.ones((n, n), dtype=bool) if hears is None else np.asarray(hears, dtype=bool)
            return tuple(i for i, p in enumerate(periods)
                         if p > 0.0 and any(h[i, j] and periods[j] > p + 1e-9 for j in range(n) if j != i))
        raise UserError(f"adaptive must be auto, none, all or robot indices; got {which!r}")
    out = tuple(sorted(set(int(i) for i in which)))
    bad = [i for i in out if not 0 <= i < n]
    if bad:
        raise UserError(f"adaptive robot {bad[0]} does not exist; there are {n} robots (0..{n - 1})")
    return out


def ensemble_robots(presets, adaptive="auto", coupling: Coupling | None = None):
    """One :class:`~corob.sim.robot.Robot`, each on its own :class:`~corob.sim.body.Body`, per
    :class:`corob.presets.Preset` (a preset may appear more than once); the robots named by
    :func:`adaptive_robots` get corob's adaptive time scale, with the preset's T0 as its base
    period (a preset's own play mode, if it has one, is kept); ``coupling`` says who hears whom for
    ``"auto"`` (None: all hear all).  Returns (robots, adaptive indices)."""
    from corob.model.adaptive import AdaptiveTimeScale
    from corob.sim.body import Body
    from corob.sim.robot import Robot

    presets = list(presets)
    which = adaptive_robots([p.t0_s for p in presets], adaptive,
                            None if coupling is None else hearing(len(presets), coupling))
    robots = []
    for i, p in enumerate(presets):
        ad = p.adaptive
        if ad is None and i in which:
            ad = AdaptiveTimeScale(base_period_s=p.t0_s)
        robots.append(Robot(p.cpg, Body(p.body), p.filter, adaptive=ad))
    return robots, which


# ---------------------------------------------------------------------------------------
# Measures


def gait_events(u, *, t0_s: float = 0.0, limb: int = 0) -> np.ndarray:
    """One robot's gait events (s): peaks of the step difference of a leg signal Re z (one per
    cycle); ``u`` (steps, 4, 3) starting at ``t0_s``.  A start transient inside ``u`` sets the
    prominence threshold, so pass the segment to be measured, not the whole run."""
    re = analysis.limb_signal(u).real[:, limb]
    return analysis.event_times(re, t0_s=t0_s)


def gait_period_s(u, *, t0_s: float = 0.0) -> float:
    """A robot's gait period (s): the median interval of its gait events (:func:`gait_events`), 0
    without two events.  Unlike the autocorrelation lag (:func:`corob.measures.analysis.period_s`) it does not
    jump to a multiple when a filter's pulses make every other cycle a little different."""
    ev = gait_events(u, t0_s=t0_s)
    return float(np.median(np.diff(ev))) if ev.size >= 2 else 0.0


@dataclass(frozen=True)
class PairLock:
    """How robot ``a``'s gait locks to robot ``b``'s: ``nm`` (n a-cycles per m b-cycles, ``"n:m"``,
    ``""`` when too short to say), its ``index`` in [0, 1] and the ``plv`` of a's events in b's cycle."""

    a: int
    b: int
    nm: str
    index: float
    plv: float
    ratio: float  #: measured gait frequency of a over b's


def pair_locking(u_a, u_b, *, t0_s: float = 0.0) -> PairLock:
    """:class:`PairLock` of two robots' traces over the same steps (each (steps, 4, 3) from ``t0_s``)."""
    ea, eb = gait_events(u_a, t0_s=t0_s), gait_events(u_b, t0_s=t0_s)
    lk = analysis.nm_locking(ea, eb)
    plv = analysis.phase_locking_value(ea, eb)
    return PairLock(0, 1, f"{lk.n}:{lk.m}" if lk.n else "", float(lk.index), float(plv), float(lk.ratio_measured))


@dataclass(frozen=True)
class DuetScores:
    """The ensemble's locking over a span: every pair (a < b), the weakest pair's index and
    n:m (``nm``, ``nm_index``), the mean PLV, and each robot's gait period (s) over the span."""

    pairs: tuple
    nm: str
    nm_index: float
    plv: float
    periods_s: tuple


def scores(u, *, start_fraction: float = 0.5, dt_s: float = units.STEP_S) -> DuetScores:
    """:class:`DuetScores` of ``u`` (n, steps, 4, 3) from ``start_fraction`` of the run on."""
    u = np.asarray(u, dtype=float)
    if u.ndim != 4 or u.shape[0] < 2 or u.shape[2:] != (4, 3):
        raise UserError(f"u must have shape (n >= 2, steps, 4, 3), got {u.shape}")
    first = int(round(start_fraction * u.shape[1]))
    seg = u[:, first:]
    t0 = first * dt_s
    pairs = []
    for a in range(u.shape[0]):
        for b in range(a + 1, u.shape[0]):
            p = pair_locking(seg[a], seg[b], t0_s=t0)
            pairs.append(PairLock(a, b, p.nm, p.index, p.plv, p.ratio))
    worst = min(pairs, key=lambda p: p.index)
    periods = tuple(gait_period_s(seg[i], t0_s=t0) for i in range(u.shape[0]))
    return DuetScores(pairs=tuple(pairs), nm=worst.nm, nm_index=worst.index,
                      plv=float(np.mean([p.plv for p in pairs])), periods_s=periods)


def locking_over_time(u_a, u_b, *, window_s: float = 6.0, every_s: float = 1.0, dt_s: float = units.STEP_S):
    """The n:m index and PLV of two robots over sliding windows: ``(t_end_s, index, plv, nm)``
    arrays, one row per window end (every ``every_s`` from the first full window)."""
    n = min(len(u_a), len(u_b))
    w = int(round(window_s / dt_s))
    hop = max(1, int(round(every_s / dt_s)))
    t_end, idx, plv, nm = [], [], [], []
    for end in range(w, n + 1, hop):
        p = pair_locking(u_a[end - w:end], u_b[end - w:end], t0_s=(end - w) * dt_s)
        t_end.append(end * dt_s)
        idx.append(p.index)
        plv.append(p.plv)
        nm.append(p.nm)
    return np.array(t_end), np.array(idx), np.array(plv), np.array(nm, dtype=object)


def cycles_to_lock(u_a, u_b, *, threshold: float = 0.9, window_s: float = 6.0, every_s: float = 0.5,
                   period_s: float | None = None) -> float:
    """Gait cycles (of robot a) until the sliding n:m index first reaches ``threshold`` and stays
    there to the end; ``inf`` if it never does.  The window's own length counts: a lock found at
    the first window end took at most that many cycles."""
    t, idx, _, _ = locking_over_time(u_a, u_b, window_s=window_s, every_s=every_s)
    if not t.size:
        return math.inf
    below = np.flatnonzero(idx < threshold)
    if below.size == 0:
        first = 0
    elif below[-1] == idx.size - 1:
        return math.inf
    else:
        first = below[-1] + 1
    per = period_s or analysis.period_s(np.asarray(u_a)[int(len(u_a) // 2):], start_fraction=0.0)
    if not per:
        return math.inf
    return float(t[first] / per)


# ---------------------------------------------------------------------------------------
# The picture: one display-only model holding every robot


class Scene:
    """N robots side by side in one display-only MuJoCo model (never stepped).

    ``Scene(bodies, spacing_m=0.6)``: robot i is the ``r{i}/`` copy of body i's MJCF, shifted
    ``spacing_m`` to the left per index (y, centred on 0); a massless free ``centre`` body,
    placed at the mean of the bases, is what a camera tracks.

    Lanes (``follow_s``, s; None: off): robots walk at different speeds and headings, and within
    seconds one camera can no longer hold both.  So the picture is a treadmill: each robot is
    shown at its own position minus a drift that follows it with this time constant (updated per
    physics step by :meth:`qpos_steps`), which brings it slowly back to its lane while every step,
    stride and turn within a few seconds is shown as simulated.  The physics never sees this.  :meth:`qpos` maps each robot's
    own qpos into the scene's.  Looks like a :class:`~corob.sim.body.Body` where a window needs it
    (``model``, ``data``, ``timestep_s``, ``base_body_id`` = the centre, ``morphology``,
    ``foot_geom_ids`` (4 n,) robot-major, ``substeps``).
    """

    def __init__(self, bodies, spacing_m: float = 0.6, follow_s: float | None = 3.0):
        import mujoco

        bodies = list(bodies)
        if not bodies:
            raise UserError("a scene needs at least one body")
        self.bodies = bodies
        self.n = len(bodies)
        self.morphology = bodies[0].morphology
        self.timestep_s = bodies[0].timestep_s
        self.substeps = bodies[0].substeps
        self.height_norm_m = bodies[0].height_norm_m
        self.offsets_y = spacing_m * (np.arange(self.n) - (self.n - 1) / 2.0)[::-1]
        parent = mujoco.MjSpec.from_string(build_mjcf(bodies[0].morphology))
        for el in (parent.body("base"),):
            parent.delete(el)
        for a in list(parent.actuators):
            parent.delete(a)
        for k in list(parent.keys):
            parent.delete(k)
        centre = parent.worldbody.add_body(name="centre", pos=[0, 0, self.height_norm_m])
        centre.add_freejoint(name="centre")
        centre.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.001, 0, 0], contype=0, conaffinity=0,
                        group=3, mass=1e-6, rgba=[0, 0, 0, 0])
        # From in front and a little to the right, so the robots stand side by side in the picture.
        centre.add_light(name="spot", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=[0, 0, 2.5], dir=[0, 0, -1],
                         diffuse=[0.7, 0.7, 0.7], cutoff=70, exponent=1, castshadow=True)
        cam = np.array([1.3 + 0.3 * self.n, -0.7, 0.6])
        look = -cam / np.linalg.norm(cam)
        right = np.cross(look, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        centre.add_camera(name="track", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM, pos=cam,
                          xyaxes=[*right, *np.cross(right, look)])
        for i, b in enumerate(bodies):
            child = mujoco.MjSpec.from_string(build_mjcf(b.morphology))
            child.delete(child.geom("floor"))
            child.delete(child.light("fill"))
            # One shadow-casting light for the scene (the centre's), not one per robot: each shadow
            # is a render pass, and a software-GL window rendering N of them starves the sound.
            child.delete(child.light("spot"))
            for k in list(child.keys):
                child.delete(k)
            frame = parent.worldbody.add_frame()
            frame.attach_body(child.body("base"), f"r{i}/", "")
        self.model = parent.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._adr = []
        for i, b in enumerate(bodies):
            adr = np.empty(b.model.nq, dtype=int)
            for jid in range(b.model.njnt):
                name = b.model.joint(jid).name
                src = int(b.model.jnt_qposadr[jid])
                dst = int(m.jnt_qposadr[m.joint(f"r{i}/{name}").id])
                width = 7 if b.model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_FREE else 1
                adr[src:src + width] = np.arange(dst, dst + width)
            self._adr.append(adr)
        self._root = [int(m.jnt_qposadr[m.joint(f"r{i}/root").id]) for i in range(self.n)]
        self._centre = int(m.jnt_qposadr[m.joint("centre").id])
        self.base_body_id = m.body("centre").id
        self.robot_base_ids = np.array([m.body(f"r{i}/base").id for i in range(self.n)])
        self.foot_geom_ids = np.array([m.geom(f"r{i}/{limb}_foot").id for i in range(self.n) for limb in LIMBS])
        self.follow_s = follow_s
        self.reset_drift()
        self.data.qpos[:] = self.model.qpos0
        self.set([b.data.qpos for b in bodies])

    def reset_drift(self) -> None:
        """Put every robot back in its lane (after the robots were reset)."""
        self.drift = np.array([b.data.qpos[b.root_qpos_adr:b.root_qpos_adr + 2] for b in self.bodies], dtype=float)

    def qpos(self, robot_qpos) -> np.ndarray:
        """The scene's qpos for each robot's own qpos (a sequence of n arrays (nq_i,))."""
        out = self.model.qpos0.copy()
        for i, q in enumerate(robot_qpos):
            out[self._adr[i]] = q
            r = self._root[i]
            if self.follow_s is not None:
                out[r:r + 2] -= self.drift[i]
            out[r + 1] += self.offsets_y[i]
        c = self._centre
        bases = np.array([out[r:r + 3] for r in self._root])
        out[c:c + 3] = bases.mean(axis=0)
        out[c + 3:c + 7] = (1, 0, 0, 0)
        return out

    def qpos_steps(self, robot_steps) -> np.ndarray:
        """(steps, nq) scene qpos from each robot's (steps, nq_i) qpos after each physics step."""
        steps = min(len(s) for s in robot_steps)
        out = np.zeros((steps, self.model.nq))
        a = 0.0 if self.follow_s is None else min(1.0, self.timestep_s / self.follow_s)
        for k in range(steps):
            if a:
                for i, srun in enumerate(robot_steps):
                    r = self.bodies[i].root_qpos_adr
                    self.drift[i] += a * (srun[k][r:r + 2] - self.drift[i])
            out[k] = self.qpos([srun[k] for srun in robot_steps])
        return out

    def set(self, robot_qpos) -> None:
        """Put the robots' current poses into :attr:`data` (and run the kinematics)."""
        import mujoco

        self.data.qpos[:] = self.qpos(robot_qpos)
        mujoco.mj_forward(self.model, self.data)
