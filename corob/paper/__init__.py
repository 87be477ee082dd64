"""The paper: its published genomes and measurements (``data``, the files in ``corob/data/paper``,
MIT) and its analyses redone on them and on corob's runs (``stats``).

The two sit at the two ends of the layers: ``data`` is read by everything above the model, and
``stats`` stands on the evolution and the preset store (``tests/test_structure.py`` holds the order).
"""

__all__ = ["data", "stats"]
