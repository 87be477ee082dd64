"""Measures: period, inter-limb correlation, gait class, Q and sync scores (``analysis``), and CPGs
run alone, without a body (``disembodied``, the surrogate of docs/model.md §8.5).

Arrays in, numbers out; built on :mod:`corob.model`.
"""

__all__ = ["analysis", "disembodied"]
