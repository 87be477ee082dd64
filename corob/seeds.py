"""The seeds of an evaluation's runs, derived from its one seed (docs/model.md §5, §11.2 item 3).

Run k of an evaluation's list of runs (ratio-major, repeats inner) draws its CPG's initial state
from seed + 3k, its filter's from seed + 3k + 1 and its stimulus jitter from seed + 3k + 2, the
reference's filter-evaluation scheme. The embodied evaluation, the disembodied surrogate, the
tempo map and the final re-evaluation all take their seeds here, so one run can be repeated on
its own from its index and the four cannot drift apart.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["RunSeeds", "run_seeds", "SEEDS_PER_RUN"]

#: Seeds one stimulated run uses: its CPG, its filter, its jitter.
SEEDS_PER_RUN = 3


class RunSeeds(NamedTuple):
    cpg: int
    filter: int
    jitter: int


def run_seeds(seed: int, k: int = 0) -> RunSeeds:
    """The seeds of run ``k`` of an evaluation seeded ``seed``: (seed + 3k, seed + 3k + 1, seed + 3k + 2)."""
    base = int(seed) + SEEDS_PER_RUN * int(k)
    return RunSeeds(base, base + 1, base + 2)
