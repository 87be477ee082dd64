"""Real recordings with human annotations: the check that renders cannot give.

The renders of ``benchmarks/musicset.py`` have exact truth but only the attacks a synthesizer
or a sample player makes; a detector chosen on them alone scored onset F 0.77 on madmom's
annotated test recording, where librosa's defaults score 1.00.  This set is real drummers in
real rooms (MDB Drums: MedleyDB's Music Delta multitracks, drum stems and full mixes) and
madmom's annotated test recording; sources, licences and how the excerpts were cut are in
``NOTICE.md`` beside this file.

The files are split once, before any tuning, into ``TUNE`` (onset detector parameters may be
chosen on these) and ``HELD_OUT`` (never tuned on: the figures that count).  The MDB tracks
were dealt alternately in alphabetical order; madmom's recording, the file the original
complaint measured, is held out.  The full mixes carry beats only: their guitars, bass and
voices have onsets that nobody annotated.

    python benchmarks/realset/__init__.py    # lists the set
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent

#: Onset parameters may be chosen on these.
TUNE = ("mdb-80srock", "mdb-britpop", "mdb-grunge", "mdb-punk", "mdb-rock", "mdb-shadows", "mdb-zeppelin")
#: Never tuned on.
HELD_OUT = ("mdb-beatles", "mdb-country1", "mdb-hendrix", "mdb-reggae", "mdb-rockabilly", "mdb-speedmetal",
            "madmom-sample")
#: Full mixes: beats only (see the module docstring).
MIXES = ("mdb-hendrix-mix", "mdb-reggae-mix", "mdb-rock-mix", "mdb-zeppelin-mix")

#: Onset F (mir_eval, 50 ms) of librosa 0.11.0's defaults (``librosa.onset.onset_detect``) on each
#: annotated file, as ``benchmarks/onsets.py`` measures it: the bar the app's detector must reach
#: (tests/test_realset.py), kept here so the tests need no librosa.
LIBROSA_DEFAULTS_F = {
    "mdb-80srock": 1.0000, "mdb-britpop": 0.9756, "mdb-grunge": 0.9157, "mdb-punk": 0.9067,
    "mdb-rock": 0.9231, "mdb-shadows": 0.6667, "mdb-zeppelin": 0.9647,
    "mdb-beatles": 0.9286, "mdb-country1": 1.0000, "mdb-hendrix": 1.0000, "mdb-reggae": 0.9412,
    "mdb-rockabilly": 0.9831, "mdb-speedmetal": 0.9538, "madmom-sample": 1.0000,
}


@dataclass(frozen=True)
class Recording:
    name: str
    path: Path  #: the audio (FLAC, 44.1 kHz, 16 bit, mono)
    split: str  #: "tune", "held-out" or "mix"
    onsets_s: np.ndarray | None  #: annotated onsets (None: not annotated, a full mix)
    beats_s: np.ndarray  #: annotated beats


def _times(path: Path) -> np.ndarray | None:
    if not path.exists():
        return None
    return np.atleast_1d(np.loadtxt(path, dtype=np.float64, ndmin=1))


def load(which: str = "all") -> list[Recording]:
    """The recordings of ``which``: "all", "tune", "held-out", "onsets" (tune + held-out: the
    files with annotated onsets) or "mix"."""
    groups = {"tune": TUNE, "held-out": HELD_OUT, "mix": MIXES}
    if which == "all":
        names = [(n, s) for s in ("tune", "held-out", "mix") for n in groups[s]]
    elif which == "onsets":
        names = [(n, s) for s in ("tune", "held-out") for n in groups[s]]
    elif which in groups:
        names = [(n, which) for n in groups[which]]
    else:
        raise ValueError(f"which must be all, tune, held-out, onsets or mix, got {which!r}")
    return [Recording(n, HERE / f"{n}.flac", s, _times(HERE / f"{n}.onsets"), _times(HERE / f"{n}.beats"))
            for n, s in names]


def read_audio(path) -> tuple[np.ndarray, float]:
    """(mono samples as float64, sample rate) of an audio file (channels averaged)."""
    import soundfile

    x, sr = soundfile.read(str(path), dtype="float64", always_2d=True)
    return x.mean(axis=1), float(sr)


def read(rec: Recording) -> tuple[np.ndarray, float]:
    """(mono samples as float64, sample rate) of a recording."""
    return read_audio(rec.path)


if __name__ == "__main__":
    for r in load():
        n_on = "-" if r.onsets_s is None else str(r.onsets_s.size)
        print(f"{r.name:18s} {r.split:9s} onsets {n_on:>3s}  beats {r.beats_s.size:3d}")
