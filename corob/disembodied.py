"""Properties of CPGs run alone, without a body: period, inter-limb correlation and gait.

The paper's data show that a robot's walking period is almost always its CPG's own
disembodied period (MODEL 8, paper-data README), so these cheap measurements stand in for
embodied ones wherever the body is not the question: ``corob cpg-props``, the filter
surrogate of the evolution engine, the notebooks.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from corob import analysis, units
from corob.cpg import CPG, initial_cpg_state, pack_cpg, run_batch
from corob.genome import CPGGenome

__all__ = ["CPGProperties", "cpg_properties"]

#: Burn-in steps before any measurement (MODEL 1.4: 1000 steps = 8.33 s).
BURN_IN_STEPS = 1000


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
    if burn_in < 0 or steps < 1:
        raise ValueError(f"burn_in must be >= 0 and steps >= 1, got {burn_in}, {steps}")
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
