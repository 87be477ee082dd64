"""Picking CPGs from a final population: the F*_m rule of the paper (docs/model.md §8.4).

For each objective m, the pick maximises sum_k F_k + z F_m over the unique genomes whose
objectives are all non-negative; z = 0, 1, 2, ... grows until the four picks differ (at
most 100 values of z).  It balances overall quality against a specialism in F_m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FmPick", "unique_genomes", "select_fm"]

MAX_Z_TRIES = 100


@dataclass(frozen=True)
class FmPick:
    """The pick for objective ``m`` (1-based): the genome, its fitness, and the z that separated the picks."""

    m: int
    alleles: tuple
    fitness: tuple
    z: int


def unique_genomes(alleles, fitness):
    """Unique genomes in first-occurrence order with the fitness of their first occurrence."""
    seen = {}
    for g, f in zip(alleles, fitness):
        g = tuple(int(a) for a in g)
        if g not in seen:
            seen[g] = tuple(float(x) for x in f)
    return list(seen.keys()), list(seen.values())


def select_fm(alleles, fitness, max_tries: int = MAX_Z_TRIES) -> list[FmPick]:
    """The F*_m picks of a population: one per objective, duplicates removed (first m kept).

    ``alleles``: genomes; ``fitness``: tuples of n objectives (all maximised).  Returns the
    distinct picks in order of m; fewer than n when z ran out before they separated, and
    none when no genome has all objectives non-negative.
    """
    genomes, fits = unique_genomes(alleles, fitness)
    keep = [i for i, f in enumerate(fits) if all(x >= 0 for x in f)]
    if not keep:
        return []
    f = np.array([fits[i] for i in keep])
    n_obj = f.shape[1]
    total = f.sum(axis=1)
    picks = None
    z_used = 0
    for z in range(max_tries):
        picks = [int(np.argmax(total + z * f[:, m])) for m in range(n_obj)]
        z_used = z
        if len(set(picks)) == n_obj:
            break
    out, seen = [], set()
    for m, p in enumerate(picks):
        if p in seen:
            continue
        seen.add(p)
        out.append(FmPick(m=m + 1, alleles=genomes[keep[p]], fitness=fits[keep[p]], z=z_used))
    return out
