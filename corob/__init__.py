"""corob: central pattern generators that fall into step with a rhythm, in a MuJoCo quadruped.

The core library: it never imports the app layer (``app/``, installed as ``corob_app``: devices,
threads, windows, logging). Its folders are its layers, lowest first; a module imports only from
its own layer and the layers before it (``tests/test_structure.py`` checks it):

1. foundations, at the top of the package: ``units`` (time bases, angle units), ``errors`` (user
   errors against bugs), ``checks`` (the valid range of every user-given value), ``seeds`` (the
   seeds of an evaluation's runs), ``fingerprint`` (where a figure was measured, docs/model.md §13);
2. ``model/``: ``genome``, ``neuron``, ``filter``, ``cpg``, ``stimulus``, ``adaptive`` (corob's
   adaptive time scale), ``reference`` (a plain NumPy port of the authors' step, for the
   exactness tests);
3. ``paper/data``: the paper's genomes and measurements (the files shipped in ``corob/data/paper``);
4. ``measures/``: ``analysis`` (period, correlation, gait, Q, sync), ``disembodied`` (CPGs run alone);
5. ``sim/``: ``body`` (the MuJoCo quadruped), ``robot`` (a CPG driving a body), ``evaluate``
   (schedules, runs and their scores), ``tempo`` (the tempo map), ``duet`` (robots that hear
   each other's footsteps);
6. ``media/``: ``sonify`` (clicks and footsteps), ``video`` (renders with their sound),
   ``duet_video`` (a duet on film);
7. the store, at the top of the package: ``presets`` (champion presets, JSON files in ``presets/``);
8. ``evolve/``: NSGA-III, checkpoints, parallel evaluation, the F*_m picks, and ``champions``
   (the pipelines that build presets: from the paper's data, from runs, adaptive);
9. ``paper/stats``: the paper's analyses;
10. the command line, at the top of the package: ``cli``.

The model and every choice corob makes are described in ``docs/model.md`` (shipped as
``corob/data/model.md``), which the docstrings cite by section.
"""

__version__ = "0.1.0"

__all__ = ["units", "errors", "checks", "seeds", "fingerprint", "model", "paper", "measures", "sim", "media", "presets", "evolve",
           "cli", "__version__"]
