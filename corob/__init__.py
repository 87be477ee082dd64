"""corob: central pattern generators that fall into step with a rhythm, in a MuJoCo quadruped.

The core library: it never imports the app layer (``app/``: devices, threads, windows, logging).
Its modules, one concept each, in layers; a module imports only from its own layer and the
layers listed before it (``tests/test_structure.py`` checks it):

1. foundations: ``units`` (time bases, angle units), ``errors`` (user errors against bugs),
   ``checks`` (the valid range of every user-given value), ``seeds`` (the seeds of an
   evaluation's runs);
2. the model: ``genome``, ``neuron``, ``filter``, ``cpg``, ``stimulus``, ``reference`` (a plain
   NumPy port of the authors' step, for the exactness tests);
3. the paper's data: ``paperdata`` (the files shipped in ``corob/data/paper``);
4. measures: ``analysis`` (period, correlation, gait, Q, sync), ``disembodied`` (CPGs run alone);
5. the simulation: ``body`` (the MuJoCo quadruped), ``robot`` (a CPG driving a body),
   ``evaluate`` (schedules, runs and their scores), ``video``, ``adaptive``, ``tempo``, ``sonify``, ``duet``
   (robots that hear each other's footsteps), ``duet_video`` (a duet on film, with its sound);
6. the store: ``presets`` (champion presets, JSON files in ``presets/``);
7. evolution: ``evolve`` (NSGA-III, checkpoints, parallel evaluation, the F*_m picks) and
   ``champions`` (the pipelines that build presets: from the paper's data, from runs, adaptive);
8. the paper's analyses: ``paperstats``;
9. the command line: ``cli``.

The model and every choice corob makes are described in ``docs/model.md`` (shipped as
``corob/data/model.md``), which the docstrings cite by section.
"""

__version__ = "0.1.0"

__all__ = ["units", "errors", "checks", "seeds", "genome", "neuron", "cpg", "filter", "stimulus", "reference", "analysis",
           "disembodied", "body", "robot", "evaluate", "video", "duet", "duet_video", "paperdata", "paperstats", "evolve", "champions", "presets", "cli",
           "__version__"]
