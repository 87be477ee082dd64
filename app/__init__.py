"""corob's app layer: devices, threads, windows and logging around the core (``corob`` never imports it).

Inputs (``keyboard``, ``metronome``, ``audio``, ``onsets``) give onset times; ``session`` paces
the robot to the wall clock and places every onset on its CPG step; ``viewer`` is the MuJoCo
window, ``rerun_log`` owns the Rerun recording; ``play`` is ``corob play``, ``cli`` the ``corob``
command. Modules inside ``app`` import each other relatively (``from .audio import ...``), so
the layer works under its installed name too.
"""

__all__ = ["audio", "cli", "keyboard", "metronome", "onsets", "play", "rerun_log", "session", "viewer"]
