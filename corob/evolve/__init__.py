"""The evolution engine: NSGA-III for CPGs and filters (docs/model.md §4, 5, 7, 8.4)."""

from corob.evolve.engine import EvolutionConfig, EvolutionError, RunState, evolve, load_run, resume
from corob.evolve.select import FmPick, select_fm, unique_genomes

__all__ = ["EvolutionConfig", "EvolutionError", "RunState", "evolve", "resume", "load_run", "FmPick", "select_fm",
           "unique_genomes"]
