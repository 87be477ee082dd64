"""The model: genomes, the modified Matsuoka neuron, the input filter, the quadruped CPG, stimuli, the metronome.

Pure NumPy and Numba, no MuJoCo: what docs/model.md §1-3 and §6 describe, and corob's adaptive
time scale (§11.2). ``reference`` is a plain NumPy port of the authors' step, kept for the
exactness tests. Every module imports only the foundations (``corob.units``, ``errors``,
``checks``, ``seeds``) and this package.
"""

__all__ = ["genome", "neuron", "filter", "cpg", "stimulus", "metronome", "adaptive", "reference"]
