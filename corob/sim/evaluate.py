"""The embodied evaluation: schedules, runs and scores of a robot (docs/model.md §4, 5).

A run (:func:`rollout`) steps a :class:`corob.sim.robot.Robot` through a :class:`Schedule` of
per-decision I_DC and theta_C, recording the base's pose before every decision and the
neurons after every CPG step.  Small pure functions turn a run into stage measures and
fitness terms, so each term can be checked on synthetic stage measurements.

* The CPG evaluation (docs/model.md §4): burn-in at I_DC 1, three 10 s stages (I_DC 1 -> 0.5, 0.5,
  0.5 -> 1; theta_C -A then +A), F1..F4 as coded, median over repeats with seeds.
* The filter evaluation (docs/model.md §5): 40 s at I_DC 0.5 with impulses every round(ratio T0)
  steps; H, T_out from the neurons, Q with the delivered period (docs/model.md §11.2 item 7).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from corob import checks, units
from corob.errors import UserError
from corob.measures import analysis
from corob.measures.analysis import UPRIGHT_H, FilterResult
from corob.model.cpg import CPG
from corob.model.stimulus import impulse_train, stimulus_period_steps
from corob.seeds import run_seeds
from corob.sim.body import Body
from corob.sim.robot import RAMP_FRAMES, Robot

__all__ = [
    "Schedule",
    "cpg_schedule",
    "constant_schedule",
    "Rollout",
    "rollout",
    "StageMeasure",
    "stage_measures",
    "fitness_terms",
    "CPGEvaluation",
    "CPGResult",
    "evaluate_cpg",
    "FilterRun",
    "FilterResult",
    "evaluate_filter",
    "stimulated_run",
    "natural_period_s",
    "natural_gait",
    "sigma0",
    "UNSTABLE_FITNESS",
    "UPRIGHT_H",
    "FILTER_RATIOS",
    "FILTER_RATIOS_FINAL",
]

#: The fitness of an evaluation whose simulation went unstable: worse than anything a
#: physical run scores (the paper's worst recorded were -6.5, -54, -5.2, 2.6), yet finite,
#: so NSGA-III's normalisation stays finite.
UNSTABLE_FITNESS = (-10.0, -60.0, -10.0, 0.0)
#: Stimulus period ratios of the filter evolution and of the final evaluation (docs/model.md §5).
FILTER_RATIOS = (0.618, 1.0, 1.618)
FILTER_RATIOS_FINAL = (0.618, 0.786, 1.0, 1.272, 1.618)

#: Frames of one stage of the CPG evaluation (docs/model.md §4); theta_C ramps over RAMP_FRAMES.
STAGE_FRAMES = 100


# --------------------------------------------------------------------------------------
# Schedules


@dataclass(frozen=True)
class Schedule:
    """Per-frame inputs of a run.  ``i_dc`` and ``theta_c`` (action units) have shape (frames,)."""

    i_dc: np.ndarray
    theta_c: np.ndarray
    burn_in_i_dc: float
    stage_frames: int

    @property
    def frames(self) -> int:
        return int(self.i_dc.shape[0])

    @property
    def stages(self) -> int:
        return max(1, self.frames // self.stage_frames)


def cpg_schedule(theta_c_amplitude: float, dc=(1.0, 0.5, 0.5, 1.0), stage_frames: int = STAGE_FRAMES,
                 ramp_frames: int = RAMP_FRAMES) -> Schedule:
    """The three-stage schedule of the CPG evaluation (docs/model.md §4).

    I_DC sweeps dc[s] -> dc[s+1] linearly within stage s (1 -> 0.5, 0.5, 0.5 -> 1); theta_C is
    -A through stage 1, then ramps to +A over the first ``ramp_frames`` of stage 2 and holds.
    The burn-in runs at dc[0].
    """
    a = checks.THETA_C_AMPLITUDE.check(theta_c_amplitude, "theta_c_amplitude")
    targets = (-a, a, a)
    n_stages = len(dc) - 1
    i_dc, theta = [], []
    for j in range(n_stages * stage_frames):
        s, m = divmod(j, stage_frames)
        i_dc.append(dc[s] + (dc[s + 1] - dc[s]) * m / stage_frames)
        prev = targets[s - 1] if s > 0 else targets[0]
        theta.append(prev + (targets[s] - prev) * min(m / ramp_frames, 1.0))
    return Schedule(np.array(i_dc), np.array(theta), float(dc[0]), stage_frames)


def constant_schedule(i_dc: float, theta_c: float, frames: int) -> Schedule:
    """Constant I_DC and theta_C for ``frames`` decisions, burn-in at the same I_DC (one stage)."""
    i_dc, theta_c = checks.I_DC.check(i_dc, "i_dc"), checks.THETA_C.check(theta_c, "theta_c")
    frames = checks.Integer(1, meaning="decisions of 0.1 s").check(frames, "frames")
    return Schedule(np.full(frames, float(i_dc)), np.full(frames, float(theta_c)), float(i_dc), frames)


# --------------------------------------------------------------------------------------
# The loop


@dataclass
class Rollout:
    """What one run of the controller-body loop recorded.  F = frames run (may stop early).

    ``position`` (F + 1, 3) base centre at the start of each frame and after the last;
    ``heading_rad`` (F + 1,); ``height_m`` and ``tilt`` (F,) at the start of each frame;
    ``u`` (12 F, 4, 3) neuron states after each CPG step; ``filter_out`` (12 F, 4) or None;
    ``targets_rad`` (F, 3, 4) rows hip, leg, knee; ``joints_rad`` (F, 3, 4) at the end of
    each frame and ``contacts`` (F, 4) (zeros unless recorded with ``detail``); ``unstable``
    the reason the run stopped early, or None.
    """

    position: np.ndarray
    heading_rad: np.ndarray
    height_m: np.ndarray
    tilt: np.ndarray
    u: np.ndarray
    filter_out: np.ndarray | None
    targets_rad: np.ndarray
    joints_rad: np.ndarray
    contacts: np.ndarray
    frames: int
    height_norm_m: float
    unstable: str | None = None
    time_scale: np.ndarray | None = None  #: (F,) the adaptive mode's c after each frame, None without it


def rollout(genome, body: Body, schedule: Schedule, *, seed: int, filter=None, stimulus=None,
            filter_seed: int | None = None, interp_chunks: int = 4, observer=None,
            observe_every: int | None = None, detail: bool = False, adaptive=None, nudge_ulps: int = 0) -> Rollout:
    """Run the controller-body loop (:class:`corob.sim.robot.Robot`) for ``schedule.frames`` decisions.

    ``genome``: CPG genome or alleles; ``filter``: filter genome, alleles or None; ``stimulus``:
    per-CPG-step impulse train of length >= 12 x frames (needs a filter).  ``seed`` seeds the
    CPG state (docs/model.md §11.1 item 3), ``filter_seed`` the filter's (default seed + 1).  The CPG (and
    filter, uncoupled, docs/model.md §11.1 item 5) burn in for 1000 steps at ``schedule.burn_in_i_dc``.
    ``observer(body, frame)``, if given, is called every ``observe_every`` physics steps
    (default: once per decision), e.g. to render a video.  ``detail`` also records joint
    angles and foot contacts every frame (the evaluation does not need them).  Stops early,
    recording the reason, if the simulation goes unstable.  ``adaptive``: the adaptive time
    scale of a preset's play mode (:class:`corob.model.adaptive.AdaptiveTimeScale`) or None.
    ``nudge_ulps`` raises the standing body by that many units in the last place of its height before
    the first step: the size of a machine's difference, which tells a chaotic run from a changed one
    (docs/model.md §13).
    """
    robot = Robot(genome, body, filter, interp_chunks, adaptive=adaptive)
    frames = schedule.frames
    spd = units.STEPS_PER_DECISION
    n_steps = frames * spd
    stim = None
    if stimulus is not None:
        if not robot.has_filter:
            raise ValueError("a stimulus needs a filter")
        stim = np.asarray(stimulus, dtype=np.float64)
        if stim.ndim != 1 or stim.shape[0] < n_steps:
            raise ValueError(f"stimulus must be a 1-D train of at least {n_steps} steps, got shape {stim.shape}")
        stim = np.ascontiguousarray(stim[:n_steps, None])
    robot.reset(seed, filter_seed, burn_in_i_dc=schedule.burn_in_i_dc, theta_c=float(schedule.theta_c[0]))
    if nudge_ulps:
        # The base's free joint: qpos[2] is its height. The body is where a machine differs (MuJoCo's
        # sin, cos and exp); a nudge of the CPG state decays to nothing in a silent neuron.
        i = body.root_qpos_adr + 2
        z = body.data.qpos[i]
        body.data.qpos[i] = z + nudge_ulps * np.spacing(z)

    rec_u = np.empty((frames, spd, 12, 1))
    rec_out = np.zeros((frames, spd, 4, 1))
    position = np.zeros((frames + 1, 3))
    heading = np.zeros(frames + 1)
    height = np.zeros(frames)
    tilt = np.zeros(frames)
    targets = np.zeros((frames, 3, 4))
    joints = np.zeros((frames, 3, 4))
    contacts = np.zeros((frames, 4), dtype=bool)
    scale = np.ones(frames) if adaptive is not None else None
    unstable = None
    done = 0
    for j in range(frames):
        position[j] = body.base_position()
        heading[j] = body.heading_rad()
        height[j] = position[j, 2]
        s = None if stim is None else stim[j * spd:(j + 1) * spd]
        tilt[j] = robot.frame(schedule.i_dc[j], schedule.theta_c[j], s, tr_u=rec_u[j], tr_out=rec_out[j],
                              observer=observer, observe_every=observe_every)
        targets[j] = robot.targets_rad
        if scale is not None:
            scale[j] = robot.time_scale
        if detail:
            joints[j] = body.joint_angles()
            contacts[j] = body.foot_contacts()
        done = j + 1
        # The full check reads MuJoCo's warning counters, which persist, so once a second is
        # enough for them; NaN and a thrown base are caught every frame by the cheap test.
        if j % 10 == 9 or j == frames - 1 or not robot.numerically_sound():
            unstable = body.instability()
            if unstable is not None:
                break
    position[done] = body.base_position()
    heading[done] = body.heading_rad()
    u_trace = rec_u[:done].reshape(done * spd, 4, 3)
    f_out = rec_out[:done].reshape(done * spd, 4) if robot.has_filter else None
    return Rollout(position=position[:done + 1], heading_rad=heading[:done + 1], height_m=height[:done],
                   tilt=tilt[:done], u=u_trace, filter_out=f_out, targets_rad=targets[:done],
                   joints_rad=joints[:done], contacts=contacts[:done], frames=done,
                   height_norm_m=body.height_norm_m, unstable=unstable,
                   time_scale=None if scale is None else scale[:done])


# --------------------------------------------------------------------------------------
# Stage measures and fitness (docs/model.md §4), small pure functions


@dataclass(frozen=True)
class StageMeasure:
    """One stage: forward distance ``y_m`` and sideways ``x_m`` in the stage-start heading frame,
    mean normalised height ``height`` and mean tilt magnitude ``tilt``."""

    y_m: float
    x_m: float
    height: float
    tilt: float


def stage_measures(r: Rollout, stage_frames: int) -> list[StageMeasure]:
    """Per-stage y, x, H, tilt of a rollout (docs/model.md §4).

    Displacement from the stage's first frame to the next stage's first frame (the last
    stage ends after the last frame: corob counts the final 0.1 s the reference missed,
    docs/model.md §10 item 14), projected on the heading at the stage start.
    """
    out = []
    for s in range(max(1, r.frames // stage_frames)):
        a, b = s * stage_frames, min((s + 1) * stage_frames, r.frames)
        dx, dy = r.position[b, :2] - r.position[a, :2]
        psi = r.heading_rad[a]
        fwd = dx * math.cos(psi) + dy * math.sin(psi)
        side = -dx * math.sin(psi) + dy * math.cos(psi)
        out.append(StageMeasure(float(fwd), float(side), float(np.mean(r.height_m[a:b]) / r.height_norm_m),
                                float(np.mean(r.tilt[a:b]))))
    return out


def f1(s: StageMeasure) -> float:
    """Backward walking in stage 1: F1 = -y_1 - 0.2 x_1^2."""
    return -s.y_m - 0.2 * s.x_m**2


def f2(s: StageMeasure) -> float:
    """Forward at 2.5 m per 10 s in stage 2: F2 = 5 y_2 - y_2^2 - 0.2 x_2^2."""
    return 5 * s.y_m - s.y_m**2 - 0.2 * s.x_m**2


def f3(s: StageMeasure) -> float:
    """Forward walking in stage 3: F3 = y_3 - 0.2 x_3^2."""
    return s.y_m - 0.2 * s.x_m**2


def f4(stages) -> float:
    """Upright and level: F4 = 6.25 mean(H) / (1 + mean(tilt))."""
    h = float(np.mean([s.height for s in stages]))
    t = float(np.mean([s.tilt for s in stages]))
    return 6.25 * h / (1 + t)


def fitness_terms(stages) -> tuple[float, float, float, float]:
    """F1..F4 as coded in the reference (docs/model.md §4), each stage with its own sideways x_j."""
    if len(stages) != 3:
        raise ValueError(f"the CPG fitness needs 3 stages, got {len(stages)}")
    return (f1(stages[0]), f2(stages[1]), f3(stages[2]), f4(stages))


# --------------------------------------------------------------------------------------
# The CPG evaluation


@dataclass(frozen=True)
class CPGEvaluation:
    """One scored evaluation: fitness F1..F4, the stages, the embodied gait (stage 2)."""

    seed: int
    fitness: tuple
    stages: tuple
    period_s: float
    corrmax: float
    corrind: int
    gait: str
    unstable: str | None = None


@dataclass(frozen=True)
class CPGResult:
    """The median fitness over repeated evaluations, and each evaluation."""

    fitness: tuple
    evaluations: tuple = field(repr=False)
    body: str = "normal"

    @property
    def median_evaluation(self) -> CPGEvaluation:
        """The evaluation with the median F4 (its stages and gait stand for the result's)."""
        return sorted(self.evaluations, key=lambda e: e.fitness[3])[len(self.evaluations) // 2]

    def as_dict(self) -> dict:
        return {"fitness": list(self.fitness), "body": self.body,
                "evaluations": [asdict(e) for e in self.evaluations]}


def _gait_of(u: np.ndarray):
    p = analysis.period_steps(u)
    _, cmax, cind = analysis.limb_correlation(u)
    return units.steps_to_s(p), float(cmax), int(cind), analysis.gait_label(cmax, cind)


def evaluate_cpg_once(genome, body: Body, seed: int, theta_c_amplitude: float | None = None,
                      interp_chunks: int = 4, nudge_ulps: int = 0) -> CPGEvaluation:
    """One evaluation on the three-stage schedule (docs/model.md §4); ``nudge_ulps`` as :func:`rollout`."""
    amp = body.morphology.theta_c_amplitude if theta_c_amplitude is None else theta_c_amplitude
    sched = cpg_schedule(amp)
    r = rollout(genome, body, sched, seed=seed, interp_chunks=interp_chunks, nudge_ulps=nudge_ulps)
    if r.unstable is not None:
        return CPGEvaluation(seed, UNSTABLE_FITNESS, (), 0.0, 0.0, 0, "walk", r.unstable)
    stages = stage_measures(r, sched.stage_frames)
    spd = units.STEPS_PER_DECISION
    period_s, cmax, cind, gait = _gait_of(r.u[STAGE_FRAMES * spd:2 * STAGE_FRAMES * spd])
    fit = fitness_terms(stages)
    if not all(math.isfinite(f) for f in fit):
        return CPGEvaluation(seed, UNSTABLE_FITNESS, tuple(stages), period_s, cmax, cind, gait, "non-finite fitness")
    return CPGEvaluation(seed, fit, tuple(stages), period_s, cmax, cind, gait)


def evaluate_cpg(genome, body="normal", *, seed: int = 111, repeats: int = 3,
                 theta_c_amplitude: float | None = None, nudge_ulps: int = 0) -> CPGResult:
    """F1..F4 of a CPG genome on a body: the median over ``repeats`` evaluations with seeds seed, seed+1, ...

    ``theta_c_amplitude`` defaults to the body's (0.05 action units for the MuJoCo bodies;
    the paper's 0.015 is :data:`corob.sim.body.PAPER_THETA_C`).
    """
    seed = checks.SEED.check(seed, "seed")
    repeats = checks.REPEATS.check(repeats, "repeats")
    if theta_c_amplitude is not None:
        theta_c_amplitude = checks.THETA_C_AMPLITUDE.check(theta_c_amplitude, "theta_c_amplitude")
    b = body if isinstance(body, Body) else Body(body)
    evals = tuple(evaluate_cpg_once(genome, b, seed + i, theta_c_amplitude, nudge_ulps=nudge_ulps)
                  for i in range(repeats))
    fit = tuple(float(np.median([e.fitness[k] for e in evals])) for k in range(4))
    return CPGResult(fitness=fit, evaluations=evals, body=b.morphology.name)


# --------------------------------------------------------------------------------------
# The filter evaluation (docs/model.md §5)


def natural_period_s(genome, body="normal", *, seed: int = 111, frames: int = 300) -> float:
    """The embodied natural period T0 in s at I_DC 0.5, theta_C 0, from the neurons (0: none)."""
    return natural_gait(genome, body, seed=seed, frames=frames)[0]


def natural_gait(genome, body="normal", *, seed: int = 111, frames: int = 300) -> tuple[float, float]:
    """(T0 in s, leg swing) of the free gait at I_DC 0.5, theta_C 0: what a stimulus is compared with."""
    seed = checks.SEED.check(seed, "seed")
    b = body if isinstance(body, Body) else Body(body)
    r = rollout(genome, b, constant_schedule(0.5, 0.0, frames), seed=seed)
    if r.unstable is not None:
        raise UserError(f"the body went unstable measuring the natural period: {r.unstable}")
    return units.steps_to_s(analysis.period_steps(r.u)), analysis.leg_swing(r.u)


def sigma0(genome, filter, *, seed: int = 111, steps: int = 4801, i_dc: float = 0.5) -> float:
    """sigma_0 of docs/model.md §5: the filter output's spread with no stimulus, disembodied, no burn-in.

    corob draws the initial state from ``seed`` (the reference used an unseeded one).
    """
    cpg = CPG(genome, filter)
    _, _, out = cpg.record_all(cpg.initial_state(seed), steps, i_dc)
    return analysis.sigma0(out)


@dataclass(frozen=True)
class FilterRun:
    """One stimulated run: ratio, delivered period, H, T_out, Q, and the gait's swing (:func:`analysis.leg_swing`)."""

    ratio: float
    period_steps: int
    height: float
    t_out_s: float
    q: float
    unstable: str | None = None
    swing: float = 0.0


def stimulated_run(genome, filter, body: Body, period_steps: int, ratio: float, t0_s: float, sigma0: float, *,
                   seed: int, jitter: float = 0.0, frames: int = 400, skip_every: int = 4, adaptive=None,
                   nudge_ulps: int = 0):
    """One stimulated run of the filter evaluation (docs/model.md §5): ``(FilterRun, Rollout, impulse train)``.

    A ``frames``-decision run at I_DC 0.5, theta_C 0, impulses every ``period_steps`` CPG steps
    with every ``skip_every``-th skipped; ``seed`` is the run's, its CPG, filter and jitter seeded by
    :func:`corob.seeds.run_seeds`.  ``adaptive``: the play mode's adaptive time scale
    (:class:`corob.model.adaptive.AdaptiveTimeScale`) or None.  :func:`evaluate_filter` and the tempo
    map (:mod:`corob.sim.tempo`) both score runs here, so the same seeds give the same numbers.
    """
    sched = constant_schedule(0.5, 0.0, frames)
    s = run_seeds(seed)
    train = impulse_train(period_steps, frames * units.STEPS_PER_DECISION, skip_every=skip_every, jitter=jitter,
                          seed=s.jitter)
    r = rollout(genome, body, sched, seed=s.cpg, filter=filter, stimulus=train, filter_seed=s.filter,
                adaptive=adaptive, nudge_ulps=nudge_ulps)
    if r.unstable is not None:
        return FilterRun(ratio, period_steps, 0.0, 0.0, 0.0, r.unstable), r, train
    t_out, q, swing = analysis.stimulated_run_scores(r.u, period_steps, ratio, t0_s, sigma0)
    run = FilterRun(ratio, period_steps, float(np.mean(r.height_m) / r.height_norm_m), t_out, q, swing=swing)
    return run, r, train


def evaluate_filter(genome, filter, body="normal", *, t0_s: float, ratios=FILTER_RATIOS, seed: int = 111,
                    repeats: int = 1, jitter: float = 0.0, frames: int = 400, skip_every: int = 4,
                    adaptive=None) -> FilterResult:
    """The filter evaluation of docs/model.md §5 with corob's Q (delivered period, true lags).

    For each ratio (ratio-major, ``repeats`` each; run i seeds the CPG with seed + 3i, the
    filter with seed + 3i + 1 and the jitter with seed + 3i + 2): a 40 s run at I_DC 0.5,
    theta_C 0, impulses every round(ratio * T0) CPG steps with every 4th skipped.
    H = mean normalised height; T_out from the neurons with lags up to 2.25 x the stimulus
    period; Q = 1 / (1 + |round(r) - r| / 0.1 + sigma_0 / 0.1), r = 2 T_out / T_in.
    ``adaptive``: the preset's adaptive time scale (:mod:`corob.model.adaptive`), None for a fixed CPG.
    """
    t0_s = checks.T0_S.check(t0_s, "t0_s")
    if isinstance(ratios, (str, bytes)) or not hasattr(ratios, "__iter__"):
        raise UserError(f"ratios must be a sequence of numbers, each {checks.RATIO.valid}, got {ratios!r}")
    ratios = tuple(checks.RATIO.check(r, "each ratio") for r in ratios)
    if not ratios:
        raise UserError(f"ratios must be a sequence of numbers, each {checks.RATIO.valid}, got ()")
    seed = checks.SEED.check(seed, "seed")
    repeats = checks.REPEATS.check(repeats, "repeats")
    jitter = checks.JITTER.check(jitter, "jitter")
    b = body if isinstance(body, Body) else Body(body)
    s0 = sigma0(genome, filter, seed=seed)
    runs = []
    i = 0
    for ratio in ratios:
        p = stimulus_period_steps(ratio, t0_s)
        for _ in range(repeats):
            runs.append(stimulated_run(genome, filter, b, p, ratio, t0_s, s0, seed=run_seeds(seed, i).cpg, jitter=jitter,
                                       frames=frames, skip_every=skip_every, adaptive=adaptive)[0])
            i += 1
    med = lambda attr, k: float(np.median([getattr(x, attr) for x in runs[k * repeats:(k + 1) * repeats]]))  # noqa: E731
    n = len(ratios)
    return FilterResult(ratios=tuple(ratios), t0_s=t0_s, sigma0=s0,
                        height=tuple(med("height", k) for k in range(n)),
                        t_out_s=tuple(med("t_out_s", k) for k in range(n)),
                        q=tuple(med("q", k) for k in range(n)), runs=tuple(runs),
                        swing=tuple(med("swing", k) for k in range(n)))
