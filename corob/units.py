"""Time bases and angle units: the one place where corob converts between them.

The reference loop (docs/model.md §1.3) runs 12 forward-Euler CPG steps of 0.16 CPG time
units ("cu") per 0.1 s decision.  Every other module converts through the names below, so
that a change of decision interval or step count happens here and nowhere else.
"""

from __future__ import annotations

import math

#: Euler step of every CPG and filter neuron, in CPG time units (docs/model.md §1.2).
DT_CU: float = 0.16
#: One decision ("Unity frame") of the reference, in seconds.
DECISION_S: float = 0.1
#: CPG steps per decision: int(0.1 / 0.16 / 0.05) = 12 in the reference (docs/model.md §1.3).
STEPS_PER_DECISION: int = 12
#: Simulated seconds per CPG step (0.1 / 12 = 8.33 ms).
STEP_S: float = DECISION_S / STEPS_PER_DECISION
#: CPG time units per second (tcon = 12 * 0.16 / 0.1 = 19.2).
CU_PER_S: float = STEPS_PER_DECISION * DT_CU / DECISION_S
#: Effective neuron time constant t0 in seconds (0.0520833 s).
T0_S: float = 1.0 / CU_PER_S
#: One "action unit" of the reference's joint commands is 90 degrees (docs/model.md §2.2, 11.5).
RAD_PER_ACTION_UNIT: float = math.pi / 2


def steps_to_s(steps: float) -> float:
    """CPG steps to seconds."""
    return steps * STEP_S


def s_to_steps(seconds: float) -> float:
    """Seconds to CPG steps (not rounded)."""
    return seconds / STEP_S


def cu_to_s(cu: float) -> float:
    """CPG time units to seconds (e.g. a brain file's ``Base period:`` header)."""
    return cu / CU_PER_S


def s_to_cu(seconds: float) -> float:
    """Seconds to CPG time units."""
    return seconds * CU_PER_S


def cu_to_steps(cu: float) -> float:
    """CPG time units to CPG steps (not rounded)."""
    return cu / DT_CU


def period_steps(period_s: float) -> int:
    """A stimulus period in whole CPG steps, rounded as the reference does (docs/model.md §3.3).

    ``round(T_cu / 0.16)`` with Python's round (ties to even), where T_cu = period_s * 19.2.
    """
    return int(round(s_to_cu(period_s) / DT_CU))


def action_to_rad(action: float):
    """Reference action units (1 = 90 degrees) to radians; works on arrays too."""
    return action * RAD_PER_ACTION_UNIT
