"""After a run: the final re-evaluation of its unique genomes, and the picks (docs/model.md §4, 5, 8.4).

Fitness found during evolution is a single noisy draw that NSGA-III rewards for being lucky
(docs/model.md §10 item 13); the re-evaluation scores every unique member again with fixed seeds
(``seed, seed + 1, ...``, median of ``repeats``) before anything is chosen from it.

* CPG runs: F1..F4, median of 15; then the F*_m picks.
* Filter runs: H and Q kept apart (docs/model.md §11.2 item 2) at the five final ratios,
  median of 5; the best filter is the one with the highest mean Q whose H is at least
  0.75 at every ratio (docs/model.md §5) and whose gait keeps at least half its free swing under the
  beats at every ratio (corob: a filter that silences the CPG scores Q = 1 on the ripple).
  A broad-tempo run (``tempo``) is screened on a dense grid of both tempo ranges, its best 8
  re-evaluated with the embodied tempo map as well, and the pick is the one that locks at the
  most tempos (:func:`tempo_rank`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from corob.evolve import parallel
from corob.evolve.engine import write_json_atomic, load_run, measured_free_swing
from corob.evolve.select import select_fm, unique_genomes
from corob.measures import analysis
from corob.measures.analysis import MIN_SWING_RATIO, UPRIGHT_H, is_upright
from corob.seeds import run_seeds

__all__ = ["finalize", "screen_filters", "screen_tempo", "tempo_rank", "FINAL", "PICKS", "FILTER_RULE", "TEMPO_RULE"]

FINAL = "final.json"
PICKS = "picks.json"
FILTER_RULE = (f"highest mean Q with H >= {UPRIGHT_H} and swing ratio >= {MIN_SWING_RATIO} at every ratio")


def _reeval_cpg(task):
    from corob.sim.evaluate import evaluate_cpg

    cfg, alleles, seed, repeats = task
    res = evaluate_cpg(alleles, parallel.worker_body(cfg.body), seed=seed, repeats=repeats,
                       theta_c_amplitude=cfg.theta_c_amplitude)
    ev = res.median_evaluation
    return {"alleles": list(alleles), "fitness": list(res.fitness), "period_s": ev.period_s,
            "corrmax": ev.corrmax, "gait": ev.gait,
            "unstable": sum(e.unstable is not None for e in res.evaluations)}


def _reeval_filter(task):
    from corob.sim.evaluate import FILTER_RATIOS_FINAL, evaluate_filter

    cfg, alleles, seed, repeats, free_swing = task
    # Isochronous beats (every 4th skipped), as presets record and `corob evaluate` re-measures them:
    # the pick is judged on the figures it will be shown with.
    fr = evaluate_filter(cfg.cpg, alleles, parallel.worker_body(cfg.body), t0_s=cfg.t0_s, ratios=FILTER_RATIOS_FINAL,
                         seed=seed, repeats=repeats)
    return {"alleles": list(alleles), "ratios": list(fr.ratios), "H": list(fr.height), "T_out_s": list(fr.t_out_s),
            "Q": list(fr.q), "sigma0": fr.sigma0, "mean_q": float(np.mean(fr.q)),
            "swing_ratio": [analysis.swing_ratio(w, free_swing) for w in fr.swing]}


#: A broad-tempo run's final screen (surrogate) and its embodied re-evaluation: ratios per range.
TEMPO_SCREEN = 40
TEMPO_RULE = (f"most tempos locked (the worse of 0.5-2.0 x T0 and 60-200 BPM, then their mean), then mean Q, "
              f"among those with H >= {UPRIGHT_H} and swing ratio >= {MIN_SWING_RATIO} at the five ratios")


def _tempo_screen_ratios(cfg) -> np.ndarray:
    """A dense log grid over both tempo ranges (:func:`corob.evolve.engine.tempo_range`), as ratios of T0."""
    from corob.evolve.engine import tempo_range

    lo, hi = tempo_range(cfg.t0_s)
    return np.geomspace(lo, hi, TEMPO_SCREEN)


def screen_tempo(cfg, genomes, *, seed: int = 111) -> list[tuple]:
    """A broad-tempo run's screen: per filter (share of a dense grid scored >= 0.9, mean score), disembodied.

    The score at a ratio is the run's objective (Q times the gait kept); one batch per ratio.
    """
    from corob.measures.disembodied import filter_scores
    from corob.sim.tempo import MIN_Q

    ratios = tuple(float(r) for r in _tempo_screen_ratios(cfg))
    sc = filter_scores(cfg.cpg, genomes, t0_s=cfg.t0_s, ratios=ratios, seeds=[seed] * len(genomes))
    obj = np.asarray([x.objectives(cfg.free_swing) for x in sc], dtype=float)  # (filters, ratios)
    return [(float(np.mean(o >= MIN_Q)), float(np.mean(o))) for o in obj]


def _reeval_tempo(task):
    """The five-ratio re-evaluation of :func:`_reeval_filter`, plus the embodied tempo map (one run a tempo)."""
    from corob.sim import tempo

    row = _reeval_filter(task)
    cfg, alleles, seed = task[0], task[1], task[2]
    tm = tempo.tempo_map(cfg.cpg, alleles, parallel.worker_body(cfg.body), t0_s=cfg.t0_s, seed=seed, repeats=1)
    row.update(coverage={r: tm.coverage(r) for r in ("ratio", "bpm")}, tempo_mean_q=tm.mean_q(),
               median_lock_beats=tm.median_lock_beats())
    return row


def tempo_rank(row) -> tuple:
    """The broad-tempo pick order: the worse range's coverage, the mean coverage, then the mean Q over the map."""
    c = row["coverage"]
    return (min(c["ratio"], c["bpm"]), (c["ratio"] + c["bpm"]) / 2, row["tempo_mean_q"], row["mean_q"])


def screen_filters(cfg, genomes, *, seed: int = 111, repeats: int = 3) -> list[float]:
    """Each filter's mean score on the disembodied surrogate at the five final ratios (median of ``repeats``).

    The score per ratio is the run's objective (Q, times the gait kept when ``cfg.free_swing``
    is set), on the final evaluation's isochronous beats.  Evolution trains on three ratios and
    soon scores 1 there for most of the population, so its fitness cannot tell which filters
    also entrain at 0.786 and 1.272 T0; this screen can, in one batch (about a second for 92).
    """
    from corob.measures.disembodied import filter_scores
    from corob.sim.evaluate import FILTER_RATIOS_FINAL

    per_seed = []
    for j in range(repeats):
        # Repeat j starts where repeat j - 1's runs (one per ratio) end: no seed is used twice.
        s = run_seeds(seed, len(FILTER_RATIOS_FINAL) * j).cpg
        sc = filter_scores(cfg.cpg, genomes, t0_s=cfg.t0_s, ratios=FILTER_RATIOS_FINAL, seeds=[s] * len(genomes))
        per_seed.append([x.objectives(cfg.free_swing) for x in sc])
    med = np.median(np.asarray(per_seed, dtype=float), axis=0)  # (filters, ratios)
    return [float(m) for m in med.mean(axis=1)]


def finalize(out, *, repeats: int | None = None, seed: int = 111, workers: int | None = None,
             backend: str = "processes", address: str | None = None, top: int | None = None) -> dict:
    """Re-evaluate the unique genomes of a run's population and pick from them.

    Writes ``final.json`` (every unique genome re-evaluated, or the ``top`` best) and
    ``picks.json`` in the run folder; returns the picks document.  A filter run evolved with the
    disembodied surrogate re-scores its 20 best embodied unless ``top`` says otherwise, ranked by
    :func:`screen_filters` (the surrogate's ranking holds up embodied, benchmarks/filter_surrogate.py);
    other runs rank by their mean evolution fitness.
    """
    out = Path(out)
    state = load_run(out)
    cfg = state.config
    genomes, fits = unique_genomes(state.population, state.fitness)
    surrogate_filter = cfg.stage == "filter" and cfg.surrogate == "disembodied"
    tempo_run = cfg.stage == "filter" and cfg.tempo
    if top is None and surrogate_filter:
        top = 8 if tempo_run else 20  # a tempo map is 34 embodied runs a filter
    if top is not None:
        if surrogate_filter and tempo_run:
            score = screen_tempo(cfg, genomes, seed=seed)
            order = sorted(range(len(genomes)), key=lambda i: score[i], reverse=True)[:top]
        elif surrogate_filter:
            score = screen_filters(cfg, genomes, seed=seed)
            order = sorted(range(len(genomes)), key=lambda i: -score[i])[:top]
        else:
            order = sorted(range(len(genomes)), key=lambda i: -sum(fits[i]) / len(fits[i]))[:top]
        genomes = [genomes[i] for i in order]
    if repeats is None:
        repeats = 15 if cfg.stage == "cpg" else 5
    if cfg.stage == "cpg":
        fn, extra = _reeval_cpg, ()
    else:
        # The embodied free gait the swing under the beats is compared with.
        fn, extra = (_reeval_tempo if cfg.tempo else _reeval_filter), (measured_free_swing(cfg.cpg, cfg.body, None),)
    tasks = [(cfg, list(g), seed, repeats, *extra) for g in genomes]
    with parallel.make_pool(workers, backend, address) as pool:
        rows = pool.map(fn, tasks)
    doc = {"stage": cfg.stage, "body": cfg.body, "seed": seed, "repeats": repeats, "generation": state.generation,
           "genomes": rows}
    write_json_atomic(out / FINAL, doc)
    if cfg.stage == "cpg":
        picks = select_fm([r["alleles"] for r in rows], [r["fitness"] for r in rows])
        by_genome = {tuple(r["alleles"]): r for r in rows}
        result = {"stage": "cpg", "rule": "F*_m", "picks": [
            {"m": p.m, "z": p.z, "alleles": list(p.alleles), "fitness": list(p.fitness),
             "period_s": by_genome[p.alleles]["period_s"], "gait": by_genome[p.alleles]["gait"]} for p in picks]}
    else:
        ok = [r for r in rows if is_upright(r["H"]) and min(r["swing_ratio"]) >= MIN_SWING_RATIO]
        best = max(ok, key=tempo_rank if cfg.tempo else (lambda r: r["mean_q"])) if ok else None
        result = {"stage": "filter", "rule": TEMPO_RULE if cfg.tempo else FILTER_RULE, "free_swing": extra[0],
                  "picks": [] if best is None else [best]}
    write_json_atomic(out / PICKS, result)
    return result
