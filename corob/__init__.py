"""corob: central pattern generators that fall into step with a rhythm, in a MuJoCo quadruped.

The core library is pure and fast: arrays in, arrays out.  Modules, one concept each:
``units``, ``genome``, ``neuron``, ``cpg``, ``filter``, ``stimulus``, ``analysis``,
``body``, ``evaluate``, ``evolve``, ``presets``.
"""

__version__ = "0.1.0"
