"""Evaluating a generation: in this process, in local worker processes, or on a Ray cluster.

Every individual carries its own evaluation seed, so the results are the same whichever
backend and however many workers evaluate them.  Each worker process compiles one MuJoCo
body per morphology once and reuses it for every evaluation it is sent.
"""

from __future__ import annotations

import multiprocessing as mp
from dataclasses import dataclass

from corob.errors import SetupError, UserError

__all__ = ["EvalResult", "evaluate_one", "worker_body", "make_pool", "LocalPool"]


@dataclass(frozen=True)
class EvalResult:
    fitness: tuple
    unstable: str | None = None


_BODIES: dict = {}  # per worker process: compiled bodies by morphology name


def worker_body(name: str):
    """This process's compiled :class:`~corob.sim.body.Body` of a morphology, built on first use."""
    from corob.sim.body import Body

    b = _BODIES.get(name)
    if b is None:
        b = _BODIES[name] = Body(name)
    return b


def evaluate_one(task) -> EvalResult:
    """Evaluate one individual: ``task = (config, generation, alleles, seed)``, config an ``EvolutionConfig``."""
    from corob.sim.evaluate import evaluate_cpg, evaluate_filter

    cfg, gen, alleles, seed = task
    body = worker_body(cfg.body)
    if cfg.stage == "cpg":
        res = evaluate_cpg(alleles, body, seed=seed, repeats=cfg.repeats, theta_c_amplitude=cfg.theta_c_amplitude)
        reasons = [e.unstable for e in res.evaluations if e.unstable]
        return EvalResult(tuple(res.fitness), reasons[0] if reasons else None)
    jitter = 0.0 if gen < cfg.noise_free_generations else cfg.jitter
    fr = evaluate_filter(cfg.cpg, alleles, body, t0_s=cfg.t0_s, ratios=cfg.ratios, seed=seed, repeats=cfg.repeats,
                         jitter=jitter)
    reasons = [r.unstable for r in fr.runs if r.unstable]
    return EvalResult(fr.objectives(cfg.free_swing), reasons[0] if reasons else None)


class LocalPool:
    """Evaluate in this process (workers = 1), in spawned processes, or through Ray's Pool."""

    def __init__(self, workers: int | None = None, backend: str = "processes", address: str | None = None):
        if backend not in ("processes", "ray"):
            raise UserError(f"backend must be 'processes' or 'ray', got {backend!r}")
        from corob import checks

        # None: every core this process may use; 0 is refused rather than read as "all".
        self.workers = checks.available_cores() if workers is None else checks.Integer(1).check(workers, "workers")
        self.backend = backend
        self._pool = None
        if backend == "ray":
            try:
                import ray
                from ray.util.multiprocessing import Pool as RayPool
            except ImportError:
                raise SetupError("the Ray backend needs ray: pip install 'corob[cluster]'") from None
            if not ray.is_initialized():
                ray.init(address=address, num_cpus=None if address else self.workers, include_dashboard=False,
                         log_to_driver=False)
            self._pool = RayPool(processes=self.workers)
        elif self.workers > 1:
            self._pool = mp.get_context("spawn").Pool(self.workers)

    def evaluate(self, cfg, gen: int, genomes: list, seeds: list) -> list[EvalResult]:
        if cfg.stage == "filter" and cfg.surrogate == "disembodied":
            from corob.measures.disembodied import filter_scores

            jitter = 0.0 if gen < cfg.noise_free_generations else cfg.jitter
            scores = filter_scores(cfg.cpg, genomes, t0_s=cfg.t0_s, ratios=cfg.ratios, seeds=seeds, jitter=jitter)
            return [EvalResult(s.objectives(cfg.free_swing)) for s in scores]
        return self.map(evaluate_one, [(cfg, gen, list(g), int(s)) for g, s in zip(genomes, seeds)])

    def map(self, fn, tasks: list) -> list:
        """``[fn(t) for t in tasks]``, in order, on this pool's workers (in this process for one)."""
        if self._pool is None:
            return [fn(t) for t in tasks]
        return list(self._pool.imap(fn, tasks, chunksize=1))

    def close(self):
        if self._pool is not None:
            self._pool.terminate()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def make_pool(workers=None, backend="processes", address=None) -> LocalPool:
    return LocalPool(workers, backend, address)
