"""After a run: the final re-evaluation of its unique genomes, and the picks (MODEL 4, 5, 8.4).

Fitness found during evolution is a single noisy draw that NSGA-III rewards for being lucky
(MODEL 10 item 13); the re-evaluation scores every unique member again with fixed seeds
(``seed, seed + 1, ...``, median of ``repeats``) before anything is chosen from it.

* CPG runs: F1..F4, median of 15; then the F*_m picks.
* Filter runs: H and Q kept apart (MODEL 11, do differently 2) at the five final ratios,
  median of 5; the best filter is the one with the highest mean Q whose H is at least
  0.75 at every ratio (MODEL 5).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from corob.evolve import parallel
from corob.evolve.engine import _write_atomic, load_run
from corob.evolve.select import select_fm, unique_genomes

__all__ = ["finalize", "FINAL", "PICKS", "UPRIGHT_H"]

FINAL = "final.json"
PICKS = "picks.json"
UPRIGHT_H = 0.75  # the paper's best-filter rule keeps H >= 0.75 (MODEL 5)


def _reeval_cpg(task):
    from corob.evaluate import evaluate_cpg
    from corob.evolve.engine import EvolutionConfig

    cfg_json, alleles, seed, repeats = task
    cfg = EvolutionConfig.from_json(cfg_json)
    res = evaluate_cpg(alleles, parallel._body(cfg.body), seed=seed, repeats=repeats,
                       theta_c_amplitude=cfg.theta_c_amplitude)
    ev = res.median_evaluation
    return {"alleles": list(alleles), "fitness": list(res.fitness), "period_s": ev.period_s,
            "corrmax": ev.corrmax, "gait": ev.gait,
            "unstable": sum(e.unstable is not None for e in res.evaluations)}


def _reeval_filter(task):
    from corob.evaluate import FILTER_RATIOS_FINAL, evaluate_filter
    from corob.evolve.engine import EvolutionConfig

    cfg_json, alleles, seed, repeats = task
    cfg = EvolutionConfig.from_json(cfg_json)
    fr = evaluate_filter(cfg.cpg, alleles, parallel._body(cfg.body), t0_s=cfg.t0_s, ratios=FILTER_RATIOS_FINAL,
                         seed=seed, repeats=repeats, jitter=cfg.jitter)
    return {"alleles": list(alleles), "ratios": list(fr.ratios), "H": list(fr.height), "T_out_s": list(fr.t_out_s),
            "Q": list(fr.q), "sigma0": fr.sigma0, "mean_q": float(np.mean(fr.q))}


def finalize(out, *, repeats: int | None = None, seed: int = 111, workers: int | None = None,
             backend: str = "processes", address: str | None = None, top: int | None = None) -> dict:
    """Re-evaluate the unique genomes of a run's population and pick from them.

    Writes ``final.json`` (every unique genome re-evaluated, or the ``top`` best by their
    mean evolution fitness) and ``picks.json`` in the run folder; returns the picks document.
    A filter run evolved with the disembodied surrogate re-scores its 20 best embodied unless
    ``top`` says otherwise (the surrogate's ranking holds up embodied, benchmarks/filter_surrogate.py).
    """
    out = Path(out)
    state = load_run(out)
    cfg = state.config
    genomes, fits = unique_genomes(state.population, state.fitness)
    if top is None and cfg.stage == "filter" and cfg.surrogate == "disembodied":
        top = 20
    if top is not None:
        order = sorted(range(len(genomes)), key=lambda i: -sum(fits[i]) / len(fits[i]))[:top]
        genomes = [genomes[i] for i in order]
    cj = cfg.to_json()
    if repeats is None:
        repeats = 15 if cfg.stage == "cpg" else 5
    fn = _reeval_cpg if cfg.stage == "cpg" else _reeval_filter
    tasks = [(cj, list(g), seed, repeats) for g in genomes]
    with parallel.make_pool(workers, backend, address) as pool:
        rows = pool.map(fn, tasks)
    doc = {"stage": cfg.stage, "body": cfg.body, "seed": seed, "repeats": repeats, "generation": state.generation,
           "genomes": rows}
    _write_atomic(out / FINAL, doc)
    if cfg.stage == "cpg":
        picks = select_fm([r["alleles"] for r in rows], [r["fitness"] for r in rows])
        by_genome = {tuple(r["alleles"]): r for r in rows}
        result = {"stage": "cpg", "rule": "F*_m", "picks": [
            {"m": p.m, "z": p.z, "alleles": list(p.alleles), "fitness": list(p.fitness),
             "period_s": by_genome[p.alleles]["period_s"], "gait": by_genome[p.alleles]["gait"]} for p in picks]}
    else:
        upright = [r for r in rows if min(r["H"]) >= UPRIGHT_H]
        best = max(upright, key=lambda r: r["mean_q"]) if upright else None
        result = {"stage": "filter", "rule": "highest mean Q with H >= 0.75 at every ratio",
                  "picks": [] if best is None else [best]}
    _write_atomic(out / PICKS, result)
    return result
