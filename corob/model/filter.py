"""The 6-neuron input filter between the stimulus and the CPG interneurons (docs/model.md §3).

The filter's dynamics are stepped inside the CPG kernel (``corob.model.cpg``), because docs/model.md §3.2
couples the two within one step: the filter steps first, then its new state's output
``M h(u - 0.15)`` enters the interneurons in the same CPG step.  This module owns what is
the filter's alone: its packed parameter vector and its seeded initial state.
"""

from __future__ import annotations

import math

import numpy as np

from corob import units
from corob.model.genome import FilterGenome, FilterParams

__all__ = ["N_FILTER", "FILTER_PACK_SIZE", "as_filter_genome", "pack_filter", "initial_filter_state"]

N_FILTER = 6

# Packed layout (index: meaning) of one filter for the kernels:
#   0: f = Gamma * dt (low-pass rate per step), 1: exp(-f) (decay per step), 2: bias c,
#   3..8: gains G_j, 9..44: W[i, j] row-major, 45..68: M[limb, neuron] row-major.
FILTER_PACK_SIZE = 69
_F, _DECAY, _BIAS, _GAINS, _W, _M = 0, 1, 2, 3, 9, 45


def as_filter_genome(filter_genome) -> FilterGenome:
    """Accept a :class:`FilterGenome` or an allele sequence."""
    if isinstance(filter_genome, FilterGenome):
        return filter_genome
    return FilterGenome.from_alleles(filter_genome)


def pack_filter(params: FilterParams) -> np.ndarray:
    """Pack decoded filter parameters into the kernel's flat vector, shape (69,)."""
    f = params.rate * units.DT_CU
    out = np.empty(FILTER_PACK_SIZE)
    out[_F] = f
    out[_DECAY] = math.exp(-f)
    out[_BIAS] = params.bias
    out[_GAINS:_W] = params.gains
    out[_W:_M] = params.weights.ravel()
    out[_M:] = params.output.ravel()
    return out


def initial_filter_state(seed) -> tuple[np.ndarray, np.ndarray]:
    """The seeded filter state of docs/model.md §1.4: for neurons 0..5 in turn u = -rng.random(), v = 0.

    Returns (u, v), each shape (6,).
    """
    rng = np.random.default_rng(seed)
    u = np.array([-rng.random() for _ in range(N_FILTER)])
    return u, np.zeros(N_FILTER)

