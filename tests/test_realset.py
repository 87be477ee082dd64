"""Real recordings in: onsets and beats on drummers in real rooms, scored with mir_eval against
human annotations (``benchmarks/realset``: MDB Drums excerpts and madmom's test recording).

The onset detector's parameters were chosen on the set's tuning files only; the held-out
files are the evidence that the choice carries over.  The renders' tests are in
``test_app_music.py``; these need no renderer, only the files in the repository."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.append(str(REPO / "benchmarks"))  # after site-packages: its modules shadow nothing

import realset  # noqa: E402

from app.beats import track_beats  # noqa: E402
from app.onsets import OnsetDetector, detect_onsets  # noqa: E402

mir_eval = pytest.importorskip("mir_eval")
pytest.importorskip("soundfile")


def onset_f(ref, est):
    return mir_eval.onset.f_measure(np.asarray(ref), np.asarray(est), window=0.05)[0]


@pytest.fixture(scope="module")
def onset_scores():
    out = {}
    for rec in realset.load("onsets"):
        x, sr = realset.read(rec)
        out[rec.name] = onset_f(rec.onsets_s, detect_onsets(x, sr))
    return out


def test_the_set_is_split_once_into_tuning_and_held_out_files_and_stays_small():
    assert not set(realset.TUNE) & set(realset.HELD_OUT) and not set(realset.MIXES) & set(realset.HELD_OUT)
    notice = (realset.HERE / "NOTICE.md").read_text()
    for rec in realset.load("all"):
        assert rec.path.exists() and rec.beats_s.size >= 4, rec.name
        assert (rec.onsets_s is None) == (rec.split == "mix"), rec.name
        assert rec.name.split("-")[0] in ("mdb", "madmom") and ("mdb-" in notice and "madmom-sample" in notice)
    assert sum(p.stat().st_size for p in realset.HERE.iterdir()) < 6_000_000


def test_on_held_out_recordings_the_onset_detector_scores_f_09_and_at_least_librosas_defaults(onset_scores):
    held = {n: onset_scores[n] for n in realset.HELD_OUT}
    librosa = np.mean([realset.LIBROSA_DEFAULTS_F[n] for n in realset.HELD_OUT])
    assert min(held.values()) >= 0.9, held
    assert np.mean(list(held.values())) >= librosa, (held, librosa)


def test_on_the_tuning_recordings_it_beats_librosas_defaults_and_no_file_falls_below_08(onset_scores):
    # The weakest (Shadows: brushes and soft rim clicks) is librosa's weakest too (0.67).
    tuned = {n: onset_scores[n] for n in realset.TUNE}
    assert min(tuned.values()) >= 0.8, tuned
    assert np.mean(list(tuned.values())) >= np.mean([realset.LIBROSA_DEFAULTS_F[n] for n in realset.TUNE]) + 0.03


def test_a_real_recording_fed_block_by_block_gives_the_onsets_of_the_whole_file():
    rec = next(r for r in realset.load("held-out") if r.name == "mdb-speedmetal")
    x, sr = realset.read(rec)
    offline = detect_onsets(x, sr)
    det = OnsetDetector(sr)
    mono = x.astype(np.float32)  # the microphone's blocks are float32
    rng = np.random.default_rng(5)
    live, i = [], 0
    while i < mono.size:
        n = int(rng.integers(1, 4096))
        live += det.process(mono[i:i + n])
        i += n
    live += det.flush(mono.size / sr)
    np.testing.assert_array_equal(np.asarray(live), offline)


def test_the_file_beat_tracker_follows_the_drummers_beat():
    f, amlt = {}, {}
    for rec in realset.load("all"):
        if rec.beats_s.size < 8:
            continue  # madmom's recording has 4 beats: too few to say
        x, sr = realset.read(rec)
        est = track_beats(x, sr)
        f[rec.name] = mir_eval.beat.f_measure(rec.beats_s, est, f_measure_threshold=0.07)
        amlt[rec.name] = mir_eval.beat.continuity(rec.beats_s, est)[3]
    # One recording (Beatles: a swung tom figure) is tracked on the off-beat: F 0, but at the
    # right tempo, which AMLt (any metrical level, off-beats allowed) counts.
    assert np.mean(list(f.values())) >= 0.9 and sorted(f.values())[1] >= 0.85, f
    assert min(amlt.values()) >= 0.85, amlt
