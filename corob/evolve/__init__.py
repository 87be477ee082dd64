"""Evolution: NSGA-III for CPGs and filters (docs/model.md §4, 5, 7, 8.4), and the pipelines that turn runs into presets.

``engine`` (configurations, generations, checkpoints), ``parallel`` (evaluation across processes
or a Ray cluster), ``select`` (the F*_m rule), ``final`` (the embodied re-evaluation and picks),
``champions`` (the paper's champions and corob's runs as presets, adaptive presets, tempo maps).
"""

from corob.evolve.engine import EvolutionConfig, EvolutionError, RunState, evolve, load_run, resume
from corob.evolve.select import FmPick, select_fm, unique_genomes

__all__ = ["EvolutionConfig", "EvolutionError", "RunState", "evolve", "resume", "load_run", "FmPick", "select_fm",
           "unique_genomes", "engine", "parallel", "select", "final", "champions"]
