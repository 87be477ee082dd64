"""Properties of CPGs run alone, without a body: period, inter-limb correlation and gait.

The paper's data show that a robot's walking period is almost always its CPG's own
disembodied period (docs/model.md §8, paper-data README), so these cheap measurements stand in for
embodied ones wherever the body is not the question: ``corob cpg-props``, the filter
surrogate of the evolution engine, the notebooks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from corob import checks, units
from corob.measures import analysis
from corob.model.cpg import BURN_IN_STEPS, initial_cpg_state, pack_cpg, run_batch
from corob.model.genome import CPGGenome
from corob.seeds import run_seeds

#: Bytes of recorded trace per batch of networks in :func:`cpg_properties` (the batch shrinks for long runs).
_TRACE_BYTES = 64 * 2**20

__all__ = ["CPGProperties", "cpg_properties", "free_swing", "filter_scores"]



@dataclass(frozen=True)
class CPGProperties:
    """What ``corob cpg-props`` prints for one genome."""

    genome: str
    period_s: float
    period_steps: int  #: the true autocorrelation lag; 0 when there is no period
    corrmax: float
    corrind: int
    gait: str

    def as_dict(self) -> dict:
        return asdict(self)


def cpg_properties(genomes, *, i_dc: float = 0.5, seed: int = 111, burn_in: int = BURN_IN_STEPS,
                   steps: int = 3600, max_lag: int | None = None, batch: int = 256) -> list[CPGProperties]:
    """Run each CPG genome from the seeded state, burn in at ``i_dc``, record ``steps`` more, measure.

    ``genomes``: CPG genomes or 32-allele sequences (duplicates are measured again, in order).
    ``max_lag`` bounds the lags searched (inclusive, steps).  The whole list runs through the
    population kernel ``batch`` networks at a time.
    """
    gs = [g if isinstance(g, CPGGenome) else CPGGenome.from_alleles(g) for g in genomes]
    i_dc = checks.I_DC.check(i_dc, "i_dc")
    seed = checks.SEED.check(seed, "seed")
    burn_in = checks.BURN_IN.check(burn_in, "burn_in")
    steps = checks.CPG_STEPS.check(steps, "steps")
    if max_lag is not None:
        max_lag = checks.MAX_LAG.check(max_lag, "max_lag")
    # The recorded traces (steps x 12 float64 per network) stay near 64 MB whatever ``steps``.
    batch = max(1, min(int(batch), _TRACE_BYTES // (steps * 12 * 8)))
    u0, v0 = initial_cpg_state(seed)
    out: list[CPGProperties] = []
    for s in range(0, len(gs), batch):
        chunk = gs[s : s + batch]
        cp = np.stack([pack_cpg(g.cpg) for g in chunk])
        n = len(chunk)
        u = np.broadcast_to(u0, (n, 4, 3))
        v = np.broadcast_to(v0, (n, 4, 3))
        warm = run_batch(cp, u, v, burn_in, i_dc)
        rec = run_batch(cp, warm.u, warm.v, steps, i_dc, record=True)
        periods = analysis.period_steps_batch(rec.trace, max_lag=max_lag)
        for g, tr, p in zip(chunk, rec.trace, periods):
            _, cmax, cind = analysis.limb_correlation(tr)
            out.append(CPGProperties(genome=str(g), period_s=units.steps_to_s(int(p)), period_steps=int(p),
                                     corrmax=float(cmax), corrind=int(cind), gait=analysis.gait_label(cmax, cind)))
    return out


def free_swing(genome, *, i_dc: float = 0.5, seed: int = 111, steps: int = 400 * 12) -> float:
    """The disembodied CPG's free leg swing (:func:`corob.measures.analysis.leg_swing`): burn-in, then ``steps`` alone.

    What :func:`filter_scores`' swing is compared with, as :func:`corob.sim.evaluate.natural_gait`'s
    swing is for the embodied evaluation.
    """
    from corob.model.cpg import CPG

    cpg = CPG(genome)
    state = cpg.advance(cpg.initial_state(seed), BURN_IN_STEPS, i_dc)
    _, u = cpg.record(state, steps, i_dc)
    return analysis.leg_swing(u)


def filter_scores(cpg_genome, filters, *, t0_s: float, ratios, seeds, jitter: float = 0.0, frames: int = 400,
                  skip_every: int = 4, i_dc: float = 0.5) -> list[analysis.FilterResult]:
    """The filter evaluation of docs/model.md §5 on the disembodied CPG, a whole population in one batch.

    The surrogate of the evolution engine: the paper's data show the embodied period is almost
    always the disembodied one, so Q can be scored without the body.  Seeds and schedule are
    those of :func:`corob.sim.evaluate.evaluate_filter` with one run per ratio: for filter i with
    seed s, run k seeds the CPG with s + 3k, the filter with s + 3k + 1, the jitter with
    s + 3k + 2; sigma_0 uses seed s (CPG) and s + 1 (filter).
    """
    from corob.model.cpg import Stepper
    from corob.model.filter import initial_filter_state, pack_filter
    from corob.model.genome import FilterGenome
    from corob.model.stimulus import impulse_train, stimulus_period_steps

    cg = cpg_genome if isinstance(cpg_genome, CPGGenome) else CPGGenome.from_alleles(cpg_genome)
    fgs = [f if isinstance(f, FilterGenome) else FilterGenome.from_alleles(f) for f in filters]
    seeds = [int(s) for s in seeds]
    if len(seeds) != len(fgs):
        raise ValueError(f"{len(fgs)} filters but {len(seeds)} seeds")
    nf, nr = len(fgs), len(ratios)
    cp1 = pack_cpg(cg.cpg)
    fpk = np.stack([pack_filter(f.params) for f in fgs])
    n_steps = frames * units.STEPS_PER_DECISION

    # sigma_0: no burn-in, no stimulus, 4801 steps.
    u = np.stack([initial_cpg_state(s)[0] for s in seeds])
    fu = np.stack([initial_filter_state(s + 1)[0] for s in seeds])
    st = Stepper(np.repeat(cp1[:, None], nf, 1), u.reshape(nf, 12).T, np.zeros((12, nf)), fpk.T, fu.T,
                 np.zeros((6, nf)), np.zeros(nf))
    s0_steps = 4801
    tr_u = np.empty((s0_steps, 12, nf))
    tr_out = np.zeros((s0_steps, 4, nf))
    st.step(s0_steps, i_dc, tr_u=tr_u, tr_out=tr_out)
    sig0 = [analysis.sigma0(tr_out[:, :, i]) for i in range(nf)]

    # Stimulated runs: network b = i * nr + k.
    b_seeds = [(s, k) for s in seeds for k in range(nr)]
    u = np.stack([initial_cpg_state(run_seeds(s, k).cpg)[0] for s, k in b_seeds])
    fu = np.stack([initial_filter_state(run_seeds(s, k).filter)[0] for s, k in b_seeds])
    nb = nf * nr
    periods = [stimulus_period_steps(r, t0_s) for r in ratios]
    stim = np.stack([impulse_train(periods[k], n_steps, skip_every=skip_every, jitter=jitter, seed=run_seeds(s, k).jitter)
                     for s, k in b_seeds]).T.copy()
    st = Stepper(np.repeat(cp1[:, None], nb, 1), u.reshape(nb, 12).T, np.zeros((12, nb)),
                 np.repeat(fpk, nr, 0).T, fu.T, np.zeros((6, nb)), np.zeros(nb))
    st.step(BURN_IN_STEPS, i_dc, coupled=False)
    tr_u = np.empty((n_steps, 12, nb))
    st.step(n_steps, i_dc, stim, tr_u=tr_u, tr_out=np.zeros((n_steps, 4, nb)))
    traces = tr_u.transpose(2, 0, 1).reshape(nb, n_steps, 4, 3)
    out = []
    for i in range(nf):
        t_out, q, swing = zip(*(analysis.stimulated_run_scores(traces[i * nr + k], periods[k], ratio, t0_s, sig0[i])
                                for k, ratio in enumerate(ratios)))
        # H = 1: the surrogate has no body to fall over.
        out.append(analysis.FilterResult(tuple(ratios), t0_s, float(sig0[i]), (1.0,) * len(ratios), tuple(t_out),
                                         tuple(q), swing=tuple(swing)))
    return out
