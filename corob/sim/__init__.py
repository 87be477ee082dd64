"""The simulation: the MuJoCo quadruped (``body``), a CPG driving it (``robot``), the evaluation
schedules and scores (``evaluate``), the tempo map (``tempo``) and robots that hear each other
(``duet``).

Built on :mod:`corob.model` and :mod:`corob.measures`; MuJoCo is imported here and nowhere below.
"""

__all__ = ["body", "robot", "evaluate", "tempo", "duet"]
