"""The disembodied surrogate of the filter stage: how much faster, and how well its front holds up embodied.

    .venv/bin/python benchmarks/filter_surrogate.py [--preset N1-1] [--pop 92] [--gens 20] [--top 12]

1. One generation of the paper's filter stage (``pop`` filters x 3 ratios x 40 s) scored
   embodied (MuJoCo, one core) and with the surrogate (the disembodied CPG, one batch):
   wall time of each, and their ratio.
2. A surrogate-only evolution of ``gens`` generations, then its best ``top`` filters
   re-scored embodied with the same seeds: the surrogate's Q against the embodied Q per
   ratio (mean absolute difference, share within 0.1) and H, and the gait-keeping objective's
   swing ratio (swing under the beats over the free swing, each measured the surrogate's way
   and the body's way).
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np

from corob import presets
from corob.evolve import EvolutionConfig, evolve
from corob.evolve.engine import _initial_population, eval_seed
from corob.measures import analysis
from corob.measures.disembodied import filter_scores, free_swing
from corob.sim.body import Body
from corob.sim.evaluate import evaluate_filter, natural_gait


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="N1-1")
    ap.add_argument("--pop", type=int, default=92)
    ap.add_argument("--gens", type=int, default=20)
    ap.add_argument("--top", type=int, default=12)
    args = ap.parse_args()
    p = presets.load(args.preset)
    body = Body(p.body)
    cfg = EvolutionConfig.paper_filter(cpg=tuple(p.cpg.alleles), t0_s=p.t0_s, pop=args.pop, body=p.body,
                                       surrogate="disembodied", seed=5)
    pop = _initial_population(cfg)
    seeds = [eval_seed(cfg.seed, 0, i) for i in range(len(pop))]
    filter_scores(p.cpg, pop[:4], t0_s=p.t0_s, ratios=cfg.ratios, seeds=seeds[:4])  # compile
    t = time.perf_counter()
    filter_scores(p.cpg, pop, t0_s=p.t0_s, ratios=cfg.ratios, seeds=seeds)
    t_sur = time.perf_counter() - t
    n_emb = min(len(pop), 16)
    t = time.perf_counter()
    for g, s in zip(pop[:n_emb], seeds[:n_emb]):
        evaluate_filter(p.cpg, g, body, t0_s=p.t0_s, ratios=cfg.ratios, seed=s)
    t_emb = (time.perf_counter() - t) * len(pop) / n_emb
    print(f"filter stage for {p.name} ({p.body}), one generation of {len(pop)} filters x {len(cfg.ratios)} ratios:")
    print(f"  embodied (one core): {t_emb:7.1f} s   surrogate (one batch): {t_sur:6.2f} s   -> {t_emb / t_sur:.0f}x faster")

    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        st = evolve(EvolutionConfig.paper_filter(cpg=tuple(p.cpg.alleles), t0_s=p.t0_s, pop=args.pop,
                                                 generations=args.gens, body=p.body, surrogate="disembodied",
                                                 seed=5), tmp, workers=1, progress=False)
        t_run = time.perf_counter() - t
    order = np.argsort([-np.mean(f) for f in st.fitness])
    seen, top = set(), []
    for i in order:
        if tuple(st.population[i]) not in seen:
            seen.add(tuple(st.population[i]))
            top.append(i)
        if len(top) == args.top:
            break
    free_sur, free_emb = free_swing(p.cpg), natural_gait(p.cpg, body)[1]
    diffs, hs, rows, swing_d = [], [], [], []
    for i in top:
        g, s = st.population[i], st.seeds[i]
        sc = filter_scores(p.cpg, [g], t0_s=p.t0_s, ratios=cfg.ratios, seeds=[s])[0]
        sq = sc.q
        emb = evaluate_filter(p.cpg, g, body, t0_s=p.t0_s, ratios=cfg.ratios, seed=s)
        diffs.extend(abs(a - b) for a, b in zip(sq, emb.q))
        swing_d.extend(abs(analysis.swing_ratio(a, free_sur) - analysis.swing_ratio(b, free_emb))
                       for a, b in zip(sc.swing, emb.swing))
        hs.extend(emb.height)
        rows.append((np.mean(sq), np.mean(emb.q), min(emb.height)))
    d = np.array(diffs)
    print(f"surrogate evolution: {args.gens} generations of {args.pop} in {t_run:.0f} s; its best {len(top)} re-scored "
          "embodied with the same seeds:")
    for sq, eq, h in rows:
        print(f"  mean Q surrogate {sq:.3f}   embodied {eq:.3f}   min H {h:.2f}")
    print(f"  |Q_surrogate - Q_embodied| per ratio: mean {d.mean():.3f}, within 0.1 for {np.mean(d <= 0.1):.0%}; "
          f"upright (H > 0.75) at every ratio: {sum(r[2] > 0.75 for r in rows)}/{len(rows)}")
    sd = np.array(swing_d)
    print(f"  swing ratio (free swing {free_sur:.3f} disembodied, {free_emb:.3f} embodied): |surrogate - embodied| "
          f"mean {sd.mean():.3f}, within 0.1 for {np.mean(sd <= 0.1):.0%}")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
