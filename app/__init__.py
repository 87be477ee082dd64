"""corob's app layer: devices, threads, windows and logging around the core (``corob`` never imports it).

Inputs (``keyboard``, ``metronome``, ``audio``, ``onsets``) give onset times; ``loop`` is the session
clock, which paces the robots to the wall clock and places every onset on its CPG step, and
``session`` (one robot) and ``duet`` (robots that hear each other) run on it; ``sound`` plays
their beats and footsteps; ``viewer`` is the MuJoCo window, ``rerun_log`` owns the Rerun recording; ``play`` is ``corob play``, ``cli`` the ``corob``
command. Modules inside ``app`` import each other relatively (``from .audio import ...``), so
the layer works under its installed name too.
"""

__all__ = ["audio", "beats", "cli", "duet", "keyboard", "loop", "metronome", "midi", "onsets", "onsets_cli", "play",
           "rerun_log", "session", "sound", "viewer"]
