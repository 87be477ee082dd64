"""NSGA-III evolution of CPGs and filters (docs/model.md §4, 5, 7), reproducible, resumable, parallel.

The loop is the paper's (docs/model.md §7): the whole population is cloned in order, neighbours
(1, 2), (3, 4), ... are crossed with probability ``cxpb`` (two-point), every child is
mutated (uniform integer, per-allele ``indpb``) and re-evaluated, and DEAP's ``selNSGA3``
keeps ``pop`` of parents + children.  Survivors keep their fitness.

Reproducibility: one seed decides everything.  Generation g's variation draws from
``SeedSequence([seed, g, 0])``, its selection from ``[seed, g, 1]``, and individual i's
evaluation seed is drawn from ``[seed, g, 2, i]``, so a run's result does not depend on
the number of workers, the backend, or whether it was interrupted and resumed.

Checkpoints: after every generation ``checkpoint.json`` (population, fitnesses, evaluation
seeds, the logbook, counts) is replaced atomically in the run folder; Ctrl-C leaves the last
complete generation there, and :func:`resume` continues to the same result as an
uninterrupted run.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from deap import base, creator, tools

from corob import __version__
from corob.errors import UserError
from corob.evolve import parallel
from corob.model.genome import ALLELE_MAX, ALLELE_MIN, CPG_LENGTH, FILTER_LENGTH, GenomeError, read_genome_file

__all__ = ["EvolutionConfig", "RunState", "evolve", "resume", "load_run", "vary", "select_nsga3",
           "eval_seed", "CHECKPOINT", "EvolutionError", "check_run_folder", "generation_ratios", "tempo_range"]

CHECKPOINT = "checkpoint.json"
CONFIG = "config.json"
FORMAT = "corob-evolution/1"

# DEAP's creator classes at module level: a worker process that unpickles an individual must find
# its class by importing this module. The class name says what it is.
if not hasattr(creator, "CorobFitness4"):
    creator.create("CorobFitness4", base.Fitness, weights=(1.0, 1.0, 1.0, 1.0))
    creator.create("CorobFitness3", base.Fitness, weights=(1.0, 1.0, 1.0))
    creator.create("CorobIndividual4", list, fitness=creator.CorobFitness4)
    creator.create("CorobIndividual3", list, fitness=creator.CorobFitness3)


class EvolutionError(UserError):
    """A run that cannot start or continue: a bad configuration, a broken checkpoint."""


@dataclass(frozen=True)
class EvolutionConfig:
    """Everything that defines a run; stored in ``config.json`` beside the checkpoint.

    Defaults are the paper's (docs/model.md §7).  ``stage`` is ``cpg`` (4 objectives: F1..F4,
    median of ``repeats``) or ``filter`` (3 objectives: H_k Q_k at ``ratios`` for the CPG
    ``cpg``, noise-free for the first ``noise_free_generations`` then ``jitter``).
    ``surrogate='disembodied'`` scores filters on the disembodied CPG (H = 1).
    ``free_swing`` (the CPG's free leg swing, measured as the evaluation measures it) turns on
    corob's gait-keeping objective, H_k Q_k min(1, swing_k / free_swing): the paper's objective
    (``None``) is maximised by filters that silence the CPG (:func:`corob.measures.analysis.gait_kept`).
    ``tempo`` turns on corob's broad-tempo objective: each generation draws three fresh stimulus
    ratios (:func:`generation_ratios`, seeded by seed and generation), one in each third (log) of
    the range both tempo ranges span (0.5-2.0 x T0 and 60-200 BPM), and scores the whole
    population and its offspring on them, so evolution cannot specialise on a grid.
    """

    stage: str = "cpg"
    body: str = "normal"
    seed: int = 1
    pop: int = 168
    partitions: int = 8
    generations: int = 200
    cxpb: float = 0.7
    indpb: float = 0.05
    repeats: int = 3
    theta_c_amplitude: float | None = None
    init_files: tuple = ()
    # Filter stage.
    cpg: tuple | None = None
    t0_s: float | None = None
    ratios: tuple = (0.618, 1.0, 1.618)
    noise_free_generations: int = 50
    jitter: float = 0.02
    surrogate: str | None = None
    free_swing: float | None = None
    tempo: bool = False

    def __post_init__(self):
        if self.stage not in ("cpg", "filter"):
            raise EvolutionError(f"stage must be 'cpg' or 'filter', got {self.stage!r}")
        from corob.sim.body import MORPHOLOGIES

        if self.body not in MORPHOLOGIES:  # checked here, not in a worker after the run folder is made
            raise EvolutionError(f"body must be one of {', '.join(sorted(MORPHOLOGIES))}, got {self.body!r}")
        if self.pop < 4 or self.pop % 4:
            raise EvolutionError(f"pop must be a positive multiple of 4 (NSGA-III's MU), got {self.pop}")
        if self.generations < 1:
            raise EvolutionError(f"generations must be >= 1, got {self.generations}")
        if not (0 <= self.cxpb <= 1 and 0 <= self.indpb <= 1):
            raise EvolutionError(f"cxpb and indpb must be probabilities, got {self.cxpb}, {self.indpb}")
        if self.repeats < 1:
            raise EvolutionError(f"repeats must be >= 1, got {self.repeats}")
        if self.surrogate not in (None, "disembodied"):
            raise EvolutionError(f"surrogate must be None or 'disembodied', got {self.surrogate!r}")
        if self.stage == "filter":
            if len(self.ratios) != 3:
                raise EvolutionError(f"the filter stage scores 3 ratios (H_k Q_k objectives), got {self.ratios!r}")
            if self.cpg is None or len(self.cpg) != CPG_LENGTH:
                raise EvolutionError("the filter stage needs the CPG genome it filters for (32 alleles)")
            if self.t0_s is None or not self.t0_s > 0:
                raise EvolutionError(f"the filter stage needs the CPG's natural period t0_s > 0, got {self.t0_s}")
            if self.free_swing is not None and not self.free_swing > 0:
                raise EvolutionError(f"free_swing must be a positive leg swing or None, got {self.free_swing!r}")
        elif self.surrogate is not None:
            raise EvolutionError("the disembodied surrogate is for the filter stage only")
        elif self.free_swing is not None:
            raise EvolutionError("free_swing (the gait-keeping objective) is for the filter stage only")
        if self.tempo and self.stage != "filter":
            raise EvolutionError("the broad-tempo objective (tempo) is for the filter stage only")

    @classmethod
    def paper_filter(cls, **kw) -> "EvolutionConfig":
        """The paper's filter-stage settings (docs/model.md §7): 92 individuals, 12 partitions, 150 generations, cxpb 1."""
        base_kw = dict(stage="filter", pop=92, partitions=12, generations=150, cxpb=1.0, repeats=1)
        base_kw.update(kw)
        return cls(**base_kw)

    @property
    def n_obj(self) -> int:
        return 4 if self.stage == "cpg" else len(self.ratios)

    @property
    def genome_length(self) -> int:
        return CPG_LENGTH if self.stage == "cpg" else FILTER_LENGTH

    def to_json(self) -> dict:
        d = asdict(self)
        d["init_files"] = list(self.init_files)
        d["ratios"] = list(self.ratios)
        d["cpg"] = None if self.cpg is None else list(self.cpg)
        return d

    @classmethod
    def from_json(cls, d: dict) -> "EvolutionConfig":
        d = dict(d)
        d["init_files"] = tuple(d.get("init_files") or ())
        d["ratios"] = tuple(d.get("ratios") or (0.618, 1.0, 1.618))
        if d.get("cpg") is not None:
            d["cpg"] = tuple(d["cpg"])
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(d) - known
        if unknown:
            raise EvolutionError(f"unknown configuration fields {sorted(unknown)}")
        return cls(**d)


def tempo_range(t0_s: float) -> tuple[float, float]:
    """The stimulus ratios both tempo ranges span for a CPG of natural period ``t0_s``: 0.5-2.0 x T0 and 60-200 BPM."""
    return min(0.5, 0.3 / t0_s), max(2.0, 1.0 / t0_s)


def generation_ratios(cfg: "EvolutionConfig", generation: int) -> tuple:
    """The ratios a generation is scored at: ``cfg.ratios``, or with ``cfg.tempo`` three drawn afresh.

    One ratio log-uniform in each third of :func:`tempo_range`, from a generator seeded by
    (seed, generation): the same run draws the same ratios, a new generation new ones.
    """
    if not cfg.tempo:
        return tuple(cfg.ratios)
    lo, hi = (math.log(x) for x in tempo_range(cfg.t0_s))
    edges = np.linspace(lo, hi, 4)
    rng = _rng(cfg.seed, generation, 2)
    return tuple(float(math.exp(rng.uniform(edges[k], edges[k + 1]))) for k in range(3))


def measured_free_swing(cpg, body: str, surrogate: str | None) -> float:
    """The CPG's free leg swing, measured as the filter evaluation will measure its swing under beats.

    Disembodied for the surrogate, on the body otherwise; 0 when the CPG does not oscillate.
    """
    if surrogate == "disembodied":
        from corob.measures.disembodied import free_swing

        return free_swing(cpg)
    from corob.sim.body import Body
    from corob.sim.evaluate import natural_gait

    return natural_gait(cpg, Body(body))[1]


def _rng(seed: int, *key) -> np.random.Generator:
    return np.random.Generator(np.random.PCG64(np.random.SeedSequence([int(seed), *map(int, key)])))


def eval_seed(seed: int, generation: int, index: int) -> int:
    """The evaluation seed of individual ``index`` of ``generation`` (independent of workers)."""
    return int(np.random.SeedSequence([int(seed), int(generation), 2, int(index)]).generate_state(1)[0] >> 1)


# --------------------------------------------------------------------------------------
# Pure operators


def two_point(a: list, b: list, rng: np.random.Generator) -> None:
    """DEAP's cxTwoPoint, drawing from ``rng``: swap the slice between two cut points, in place."""
    size = min(len(a), len(b))
    p1 = int(rng.integers(1, size + 1))
    p2 = int(rng.integers(1, size))
    if p2 >= p1:
        p2 += 1
    else:
        p1, p2 = p2, p1
    a[p1:p2], b[p1:p2] = b[p1:p2], a[p1:p2]


def mutate_uniform_int(g: list, indpb: float, rng: np.random.Generator) -> None:
    """DEAP's mutUniformInt on alleles 1..10, drawing from ``rng``, in place."""
    for i in range(len(g)):
        if rng.random() < indpb:
            g[i] = int(rng.integers(ALLELE_MIN, ALLELE_MAX + 1))


def vary(parents: list, cxpb: float, indpb: float, rng: np.random.Generator) -> list:
    """DEAP's varAnd with mutpb = 1 (docs/model.md §7): clones crossed in neighbour pairs, all mutated."""
    kids = [list(p) for p in parents]
    for i in range(1, len(kids), 2):
        if rng.random() < cxpb:
            two_point(kids[i - 1], kids[i], rng)
    for k in kids:
        mutate_uniform_int(k, indpb, rng)
    return kids


def _individual(n_obj: int, alleles, fitness):
    cls = creator.CorobIndividual4 if n_obj == 4 else creator.CorobIndividual3
    ind = cls(alleles)
    ind.fitness.values = tuple(fitness)
    return ind


def select_nsga3(alleles: list, fitness: list, k: int, ref_points: np.ndarray, seed: int) -> list[int]:
    """Indices of the ``k`` individuals DEAP's ``selNSGA3`` keeps, reproducibly and NaN-free.

    DEAP's niching shuffles with the global ``numpy.random``; it is seeded here from ``seed``
    and restored afterwards, so no global state leaks.  Guards against DEAP's NSGA-III
    faults with duplicates and identical fitnesses (DEAP issues 534, 661): non-finite
    objectives are replaced by the worst finite value before selection, division warnings
    are silenced (DEAP adds eps), and a result with duplicated members is refused.
    """
    n_obj = len(fitness[0])
    f = np.array(fitness, dtype=float)
    bad = ~np.isfinite(f)
    if bad.any():
        finite_min = np.where(np.isfinite(f), f, np.inf).min(axis=0)
        finite_min = np.where(np.isfinite(finite_min), finite_min, 0.0)
        f = np.where(bad, finite_min - 1.0, f)
    inds = [_individual(n_obj, [i], row) for i, row in enumerate(f)]
    state = np.random.get_state()
    np.random.seed(seed % (2**32))
    try:
        with warnings.catch_warnings(), np.errstate(all="ignore"):
            warnings.simplefilter("ignore", RuntimeWarning)
            chosen = tools.selNSGA3(inds, k, ref_points)
    finally:
        np.random.set_state(state)
    idx = [c[0] for c in chosen]
    if len(idx) != k or len(set(idx)) != k:
        raise RuntimeError(f"NSGA-III selection returned {len(idx)} individuals, {len(set(idx))} distinct, for k={k}")
    return idx


# --------------------------------------------------------------------------------------
# Run state and checkpoints


@dataclass
class RunState:
    """A run between generations: what ``checkpoint.json`` holds."""

    config: EvolutionConfig
    generation: int  #: the last completed generation (0 = the initial population)
    population: list
    fitness: list
    seeds: list  #: evaluation seed of each member (from the generation it was evaluated in)
    logbook: list = field(default_factory=list)
    evaluations: int = 0
    wall_s: float = 0.0
    unstable: int = 0

    def to_json(self) -> dict:
        return {"format": FORMAT, "corob_version": __version__, "config": self.config.to_json(),
                "generation": self.generation, "population": self.population, "fitness": self.fitness,
                "seeds": self.seeds, "logbook": self.logbook, "evaluations": self.evaluations,
                "wall_s": self.wall_s, "unstable": self.unstable}


def write_json_atomic(path: Path, obj) -> None:
    """Write ``obj`` as JSON under a temporary name beside ``path``, then move it into place (never half a file)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(obj))
    os.replace(tmp, path)


def save(state: RunState, out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / CHECKPOINT, state.to_json())


def load_run(out) -> RunState:
    """Load a run folder's checkpoint; a clear error if it is missing or broken."""
    out = Path(out)
    p = out / CHECKPOINT
    if not p.exists():
        raise EvolutionError(f"{out}: no {CHECKPOINT}; is this a corob evolution folder?")
    try:
        d = json.loads(p.read_text())
        if d.get("format") != FORMAT:
            raise EvolutionError(f"{p}: format {d.get('format')!r}, expected {FORMAT!r}")
        cfg = EvolutionConfig.from_json(d["config"])
        st = RunState(config=cfg, generation=int(d["generation"]), population=[list(map(int, g)) for g in d["population"]],
                      fitness=[list(map(float, f)) for f in d["fitness"]], seeds=list(map(int, d["seeds"])),
                      logbook=list(d["logbook"]), evaluations=int(d["evaluations"]), wall_s=float(d["wall_s"]),
                      unstable=int(d.get("unstable", 0)))
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, EvolutionError):
            raise
        raise EvolutionError(f"{p}: broken checkpoint ({type(e).__name__}: {e})") from None
    if len(st.population) != cfg.pop or len(st.fitness) != cfg.pop or len(st.seeds) != cfg.pop:
        raise EvolutionError(f"{p}: broken checkpoint (population of {len(st.population)}, expected {cfg.pop})")
    for i, (g, f) in enumerate(zip(st.population, st.fitness)):
        if len(g) != cfg.genome_length or any(not ALLELE_MIN <= a <= ALLELE_MAX for a in g):
            raise EvolutionError(f"{p}: broken checkpoint (member {i} is not a {cfg.stage} genome of "
                                 f"{cfg.genome_length} alleles in {ALLELE_MIN}..{ALLELE_MAX}: {g})")
        if len(f) != cfg.n_obj:
            raise EvolutionError(f"{p}: broken checkpoint (member {i} has {len(f)} objectives, expected {cfg.n_obj})")
    if not 0 <= st.generation < cfg.generations:
        raise EvolutionError(f"{p}: broken checkpoint (generation {st.generation} of {cfg.generations})")
    return st


def check_run_folder(out, name: str = "out") -> Path:
    """``out`` as a Path if a new run may start there: missing, empty, or holding only a corob run's
    configuration from a start that never reached its first checkpoint.  Anything else the user keeps
    there is refused, never overwritten."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise EvolutionError(f"{name} {str(out)!r} is a file; a run needs a new or empty folder")
    if (out / CHECKPOINT).exists():
        raise EvolutionError(f"{out} already holds a run; use resume, or choose another folder")
    if out.is_dir():
        foreign = []
        for e in sorted(out.iterdir()):
            if e.name == CONFIG and e.is_file():
                try:
                    EvolutionConfig.from_json(json.loads(e.read_text()))
                    continue  # a corob run that stopped before its first checkpoint
                except (OSError, ValueError, TypeError, KeyError):
                    pass
            foreign.append(e.name)
        if foreign:
            shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
            raise EvolutionError(f"{name} {str(out)!r} holds files that are not a corob run ({shown}); "
                                 "choose a new or empty folder")
    return out


# --------------------------------------------------------------------------------------
# The loop


def _initial_population(cfg: EvolutionConfig) -> list:
    rng = _rng(cfg.seed, 0, 3)
    seeded: list = []
    for f in cfg.init_files:
        try:
            gf = read_genome_file(f)
        except GenomeError as e:
            raise EvolutionError(f"--init: {e}") from None
        for r in gf.records:
            if len(r.alleles) == cfg.genome_length and list(r.alleles) not in seeded:
                seeded.append(list(r.alleles))
    if len(seeded) > cfg.pop:
        pick = np.sort(rng.choice(len(seeded), cfg.pop, replace=False))
        seeded = [seeded[i] for i in pick]
    fill = [list(map(int, rng.integers(ALLELE_MIN, ALLELE_MAX + 1, cfg.genome_length)))
            for _ in range(cfg.pop - len(seeded))]
    return seeded + fill


def _log_row(gen: int, evals: int, fitness: list, wall_s: float) -> dict:
    f = np.array(fitness)
    return {"gen": gen, "evals": evals, "std": f.std(0).tolist(), "min": f.min(0).tolist(),
            "avg": f.mean(0).tolist(), "max": f.max(0).tolist(), "wall_s": wall_s}


def _progress(state: RunState, rate: float) -> None:
    row = state.logbook[-1]
    cfg = state.config
    tag = "HQG" if cfg.free_swing is not None else "HQ"  # G: times the gait kept
    names = ([f"F{k + 1}" for k in range(4)] if cfg.stage == "cpg" else
             [f"{tag}@{r:.2f}" for r in generation_ratios(cfg, state.generation)])
    best = "  ".join(f"{n} {v:7.3f}" for n, v in zip(names, row["max"]))
    tty = sys.stderr.isatty()
    last = state.generation + 1 == state.config.generations
    print(f"{chr(13) if tty else ''}gen {state.generation + 1:4d}/{state.config.generations}  {rate:6.1f} eval/s  "
          f"best {best}", end="\n" if (last or not tty) else "", file=sys.stderr, flush=True)


def evolve(cfg: EvolutionConfig, out, *, workers: int | None = None, backend: str = "processes",
           address: str | None = None, progress: bool = True, stop_after: int | None = None) -> RunState:
    """Start a run in the folder ``out`` (which must not hold one already) and run it to the end.

    ``stop_after`` stops after that many generations of this call (for tests and budgets);
    the checkpoint can be resumed.
    """
    out = check_run_folder(out)
    pop = _initial_population(cfg)  # reads the --init files: refused before the folder is touched
    with parallel.make_pool(workers, backend, address) as pool:
        out.mkdir(parents=True, exist_ok=True)
        write_json_atomic(out / CONFIG, cfg.to_json())
        seeds = [eval_seed(cfg.seed, 0, i) for i in range(cfg.pop)]
        t = time.perf_counter()
        results = pool.evaluate(replace(cfg, ratios=generation_ratios(cfg, 0)), 0, pop, seeds)
        dt = time.perf_counter() - t
        fit = [list(r.fitness) for r in results]
        state = RunState(cfg, 0, pop, fit, seeds, [_log_row(0, len(pop), fit, dt)], len(pop), dt,
                         sum(r.unstable is not None for r in results))
        save(state, out)
        if progress:
            _progress(state, len(pop) / max(dt, 1e-9))
        return _continue(state, out, pool, progress, None if stop_after is None else stop_after - 1)


def resume(out, *, workers: int | None = None, backend: str = "processes", address: str | None = None,
           progress: bool = True, stop_after: int | None = None, generations: int | None = None) -> RunState:
    """Continue the run in ``out`` from its checkpoint (optionally extending ``generations``)."""
    out = Path(out)
    state = load_run(out)
    if generations is not None:
        if isinstance(generations, bool) or not isinstance(generations, int) or generations <= state.generation:
            raise EvolutionError(f"generations must be a whole number >= the {state.generation + 1} "
                                 f"generations done in {out}, got {generations!r}")
        state.config = replace(state.config, generations=generations)
    with parallel.make_pool(workers, backend, address) as pool:
        if generations is not None:  # written once everything it needs is known good
            write_json_atomic(out / CONFIG, state.config.to_json())
        return _continue(state, out, pool, progress, stop_after)


def _continue(state: RunState, out: Path, pool, progress: bool, stop_after: int | None) -> RunState:
    cfg = state.config
    ref_points = tools.uniform_reference_points(cfg.n_obj, cfg.partitions)
    done = 0
    try:
        while state.generation + 1 < cfg.generations and (stop_after is None or done < stop_after):
            gen = state.generation + 1
            kids = vary(state.population, cfg.cxpb, cfg.indpb, _rng(cfg.seed, gen, 0))
            seeds = [eval_seed(cfg.seed, gen, i) for i in range(len(kids))]
            t = time.perf_counter()
            if cfg.tempo:
                # Fresh ratios every generation: parents and offspring are scored on the same ones.
                gcfg = replace(cfg, ratios=generation_ratios(cfg, gen))
                both = state.population + kids
                seeds = [eval_seed(cfg.seed, gen, i) for i in range(len(both))]
                results = pool.evaluate(gcfg, gen, both, seeds)
                fitness = [list(r.fitness) for r in results]
                all_seeds = seeds
            else:
                results = pool.evaluate(cfg, gen, kids, seeds)
                fitness = state.fitness + [list(r.fitness) for r in results]
                all_seeds = state.seeds + seeds
            dt = time.perf_counter() - t
            alleles = state.population + kids
            sel_seed = int(np.random.SeedSequence([cfg.seed, gen, 1]).generate_state(1)[0])
            keep = select_nsga3(alleles, fitness, cfg.pop, ref_points, sel_seed)
            state = RunState(cfg, gen, [alleles[i] for i in keep], [fitness[i] for i in keep],
                             [all_seeds[i] for i in keep], state.logbook, state.evaluations + len(results),
                             state.wall_s + dt, state.unstable + sum(r.unstable is not None for r in results))
            state.logbook = state.logbook + [_log_row(gen, len(kids), state.fitness, dt)]
            save(state, out)
            done += 1
            if progress:
                _progress(state, len(kids) / max(dt, 1e-9))
    except KeyboardInterrupt:
        print(f"\ninterrupted: generation {state.generation} is checkpointed in {out}; "
              f"continue with: corob evolve resume {out}", file=sys.stderr)
        raise
    return state
