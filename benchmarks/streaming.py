"""A streaming detector fed as a live input feeds it: the one loop the benchmarks time and score.

``hop_by_hop(det, x, sr)`` gives ``det.process`` one hop (``det.hop`` samples) at a time, as a
microphone's callback does, and returns each event with how long after its time it was declared
(the end of the hop that declared it, minus the event's time; negative: predicted ahead).
Works for :class:`app.onsets.OnsetDetector` and :class:`app.beats.LiveBeatTracker` alike.
"""

from __future__ import annotations

import numpy as np

__all__ = ["hop_by_hop"]


def hop_by_hop(det, x, sr: float) -> tuple[np.ndarray, np.ndarray]:
    """(event times in s, their waits in s), each shape (n,), of ``det`` fed ``x`` one hop at a time."""
    events, waits = [], []
    for i in range(0, x.size, det.hop):
        for t in det.process(x[i:i + det.hop]):
            events.append(t)
            waits.append((i + det.hop) / sr - t)
    return np.asarray(events, dtype=np.float64), np.asarray(waits, dtype=np.float64)
