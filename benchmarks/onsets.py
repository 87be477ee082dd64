"""Onsets and beats on renders and real recordings: corob's detectors against librosa and aubio, by mir_eval.

Two sets.  The renders, ``benchmarks/musicset.py`` (General-MIDI renderings with fluidsynth,
Hydrogen drum-kit patterns, clipping, silence, noise; truth from the scores), and the real
recordings, ``benchmarks/realset`` (MDB Drums excerpts and madmom's test recording, human
annotations), split into files the onset parameters were tuned on and files held out.
"corob previous" is the detector before the real recordings existed (HFC, threshold 0.5):
the before/after of the change they caused.  Per file and detector:
onset F-measure, precision, recall (mir_eval, 50 ms window), the mean timing error of the
matched onsets, and for the streaming detectors the longest wait from an onset's reported
time to its declaration, fed one hop at a time.  Beats: F-measure (mir_eval, 70 ms) of the
whole-file tracker, the causal tracker (whole file, and after the first 8 beats) and
librosa's ``beat_track``; on the real recordings also the continuity measures (CMLt, AMLt,
70 ms / 17.5 %) and, with ``--external-python PY``, the trackers that need their own
environment (madmom's DBN, Beat This!; ``benchmarks/beats_external.py``).  Then steady sounds (onsets counted: none is right after the
start), and with ``--lock`` the robot on the pop groove: the PLV of its gait events against
the true beats after 8 beats, fed the beats or the onsets (what ``corob play --input
song.wav --headless`` does, in the same headless session).

    python benchmarks/onsets.py [--cache DIR] [--lock] [--no-librosa] [--real-only] [--external-python PY]

Needs the ``bench`` extra (mir_eval, librosa) and, for the renders, the music set's Debian
packages.  mir_eval's beat scores are not trimmed (``mir_eval.beat.trim_beats`` drops the first
5 s, most of an 8-s excerpt).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

for _p in (Path(__file__).resolve().parent, Path(__file__).resolve().parents[1]):  # run as a script
    if str(_p) not in sys.path:
        sys.path.insert(0, str(_p))

import musicset  # noqa: E402
import realset  # noqa: E402
from onset_hfc_v1 import detect_onsets_hfc  # noqa: E402
from spectral_flux_v0 import detect_onsets_v0  # noqa: E402
from streaming import hop_by_hop  # noqa: E402

from app.beats import LiveBeatTracker, track_beats  # noqa: E402
from app.onsets import OnsetDetector, detect_onsets  # noqa: E402


def _aubio_raw(method):
    """aubio's onset detector as it comes (1024/256, its default threshold), streamed by hops."""
    def run(x, sr):
        import aubio

        o = aubio.onset(method, 1024, 256, int(sr))
        xx = np.concatenate([x, np.zeros(4096)]).astype(np.float32)
        out = []
        for i in range(0, xx.size - 256, 256):
            if o(xx[i:i + 256])[0]:
                out.append(o.get_last_s())
        return np.asarray(out)
    return run


def _librosa_onsets(x, sr):
    import librosa

    return librosa.onset.onset_detect(y=x.astype(np.float32), sr=int(sr), units="time")


def _librosa_beats(x, sr):
    import librosa

    _, b = librosa.beat.beat_track(y=x.astype(np.float32), sr=int(sr), units="time")
    return np.asarray(b)


#: The detector before the real recordings: aubio HFC at threshold 0.5 (chosen on renders alone).
PREVIOUS = {"threshold": 0.5}


def _corob_previous(x, sr):
    return detect_onsets_hfc(x, sr, **PREVIOUS)


def corob_latency(x, sr):
    """(onsets, longest wait in ms from an onset's reported time to its declaration) fed hop by hop."""
    det = OnsetDetector(sr)
    out, waits = hop_by_hop(det, x, sr)
    return out, 1e3 * waits.max(initial=0.0), 1e3 * det.latency_s


def onset_scores(ref, est):
    import mir_eval

    ref, est = np.asarray(ref, float), np.asarray(est, float)
    if ref.size == 0:
        return None
    if est.size == 0:
        return 0.0, 0.0, 0.0, float("nan")
    f, p, r = mir_eval.onset.f_measure(ref, est, window=0.05)
    m = mir_eval.util.match_events(ref, est, 0.05)
    err = float(np.mean([est[j] - ref[i] for i, j in m])) * 1e3 if m else float("nan")
    return f, p, r, err


def beat_f(ref, est, after=None):
    import mir_eval

    ref, est = np.asarray(ref, float), np.asarray(est, float)
    if after is not None:
        ref, est = ref[ref > after], est[est > after]
    if ref.size == 0 or est.size == 0:
        return 0.0
    return float(mir_eval.beat.f_measure(ref, est, f_measure_threshold=0.07))


def beat_scores(ref, est):
    """(F 70 ms, CMLt, AMLt) by mir_eval, untrimmed."""
    import mir_eval

    ref, est = np.asarray(ref, float), np.asarray(est, float)
    if ref.size < 2 or est.size < 2:
        return (beat_f(ref, est), 0.0, 0.0)
    _, cmlt, _, amlt = mir_eval.beat.continuity(ref, est)
    return beat_f(ref, est), float(cmlt), float(amlt)


def external_beats(python, files):
    """{tracker: {file: beats or "error: ..."}} from ``benchmarks/beats_external.py`` run by ``python``."""
    script = Path(__file__).resolve().parent / "beats_external.py"
    run = subprocess.run([python, str(script), *map(str, files)], capture_output=True, text=True, timeout=1800)
    if run.returncode != 0:
        tail = (run.stderr.strip().splitlines() or ["no output"])[-1]
        return {"external": {str(f): f"error: {tail}" for f in files}}
    return json.loads(run.stdout)


def real_onsets(detectors):
    """The onset table on the real recordings; returns {detector: {split: [F per file]}}."""
    print("## Real recordings: onset F / P / R (mir_eval, 50 ms); tune = parameters chosen on it\n")
    print("| file | split | onsets | " + " | ".join(detectors) + " |")
    print("|---|---|---|" + "---|" * len(detectors))
    per = {name: {} for name in detectors}
    for rec in realset.load("onsets"):
        x, sr = realset.read(rec)
        cells = []
        for name, f in detectors.items():
            s = onset_scores(rec.onsets_s, np.asarray(f(x, sr)))
            per[name].setdefault(rec.split, []).append(s[0])
            cells.append(f"{s[0]:.2f} / {s[1]:.2f} / {s[2]:.2f}")
        print(f"| {rec.name} | {rec.split} | {rec.onsets_s.size} | " + " | ".join(cells) + " |")
    print()
    for split in ("tune", "held-out"):
        print(f"mean F, {split}: " + ", ".join(f"{k} {np.mean(v[split]):.3f} (min {np.min(v[split]):.2f})"
                                              for k, v in per.items()))
    return per


def real_beats(use_librosa, external_python):
    recs = [r for r in realset.load("all") if r.beats_s.size >= 4]
    cols = {"corob file (track_beats)": lambda x, sr, r: track_beats(x, sr),
            "corob live (aubio tempo)": lambda x, sr, r: np.asarray(LiveBeatTracker(sr).process(x))}
    if use_librosa:
        cols["librosa beat_track"] = lambda x, sr, r: _librosa_beats(x, sr)
    ext = external_beats(external_python, [r.path for r in recs]) if external_python else {}
    for tracker, by_file in ext.items():
        cols[tracker] = lambda x, sr, r, by_file=by_file: by_file[str(r.path)]
    print("\n## Real recordings: beats F (70 ms) / CMLt / AMLt, untrimmed\n")
    print("| file | beats | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    means = {c: [] for c in cols}
    errors = {}
    for rec in recs:
        x, sr = realset.read(rec)
        cells = []
        for c, f in cols.items():
            got = f(x, sr, rec)
            if isinstance(got, str):
                errors[c] = got
                cells.append("-")
                continue
            s = beat_scores(rec.beats_s, got)
            means[c].append(s)
            cells.append(f"{s[0]:.2f} / {s[1]:.2f} / {s[2]:.2f}")
        print(f"| {rec.name} | {rec.beats_s.size} | " + " | ".join(cells) + " |")
    print("| **mean** | | " + " | ".join(" / ".join(f"{v:.2f}" for v in np.mean(m, axis=0)) if m else "-"
                                     for m in means.values()) + " |")
    for c, why in errors.items():
        print(f"\n{c}: {why}")


def steady_signals(sr=44100, seconds=3.0):
    t = np.arange(int(seconds * sr)) / sr
    return sr, {
        "sine 440 Hz": 0.5 * np.sin(2 * np.pi * 440 * t),
        "hum 50 Hz -50 dBFS": 10 ** (-50 / 20) * np.sin(2 * np.pi * 50 * t),
        "C major chord": 0.2 * sum(np.sin(2 * np.pi * f * t) for f in (261.63, 329.63, 392.0)),
        "white noise 0 dBFS": np.random.default_rng(0).uniform(-1, 1, t.size),
    }


def robot_lock(wav, beats_true, events, preset_name=None):
    """(mean PLV over limbs, n:m) of the gait events against the true beats after the 8th, in the
    headless session ``corob play --input wav --headless --events events`` runs."""
    from corob import presets, units
    from corob.measures import analysis
    from app.audio import FileSource
    from app.session import Session

    class Collect:
        def __init__(self):
            self.u = []

        def frame(self, rec, scores, body):
            self.u.append(rec.u)

        def event(self, *a):
            pass

    p = presets.load(preset_name or presets.default_name())
    beats_true = np.asarray(beats_true)
    src = FileSource(wav, play=False, events=events)
    sink = Collect()
    Session(p.robot(), src, sinks=[sink], realtime=False,  # played as the preset records (adaptive mode too)
            duration_s=float(beats_true[-1]) + 0.5).run()
    u = np.concatenate(sink.u)
    t8 = float(beats_true[7])
    k = np.arange(len(u)) * units.STEP_S >= t8
    plvs, nm = analysis.limb_locking(u[k], beats_true[beats_true >= t8], t0_s=t8)
    return float(np.mean(plvs)), f"{nm.n}:{nm.m} index {nm.index:.2f}", p.name, p.t0_s


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=str(Path(tempfile.gettempdir()) / "corob-musicset"))
    ap.add_argument("--lock", action="store_true", help="also the robot's PLV on pop grooves")
    ap.add_argument("--no-librosa", action="store_true")
    ap.add_argument("--real-only", action="store_true", help="only the real recordings (no renders needed)")
    ap.add_argument("--external-python", metavar="PY",
                    help="an interpreter with madmom / beat_this installed, for their beat columns")
    args = ap.parse_args()
    real_detectors = {"corob previous": _corob_previous, "corob": detect_onsets}
    if not args.no_librosa:
        real_detectors["librosa defaults"] = _librosa_onsets
    real_onsets(real_detectors)
    real_beats(not args.no_librosa, args.external_python)
    if args.real_only:
        return
    print()
    pieces = musicset.build(Path(args.cache))
    detectors = {"corob v0": detect_onsets_v0, "corob previous": _corob_previous, "corob": detect_onsets,
                 "aubio specflux": _aubio_raw("specflux"), "aubio hfc": _aubio_raw("hfc")}
    if not args.no_librosa:
        detectors["librosa"] = _librosa_onsets
    print("## Onsets: F / P / R / mean error (ms); corob's streaming wait (max, bound)\n")
    print("| file | clear | " + " | ".join(detectors) + " | corob wait max / bound (ms) |")
    print("|---|---|" + "---|" * (len(detectors) + 1))
    worst = {}
    for p in pieces:
        x, sr = realset.read_audio(Path(args.cache) / p.wav)
        cells = []
        for name, f in detectors.items():
            est = np.asarray(f(x, sr))
            s = onset_scores(p.onsets_s, est)
            if s is None:
                cells.append(f"{est.size} onsets")
            else:
                cells.append(f"{s[0]:.2f} / {s[1]:.2f} / {s[2]:.2f} / {s[3]:+.1f}")
                if p.clear:
                    worst[name] = min(worst.get(name, 1.0), s[0])
        _, wait, bound = corob_latency(x, sr)
        print(f"| {p.name} | {'yes' if p.clear else 'no'} | " + " | ".join(cells) + f" | {wait:.1f} / {bound:.1f} |")
    print("\nlowest F on the clear files: " + ", ".join(f"{k} {v:.2f}" for k, v in worst.items()))

    sr, steady = steady_signals()
    print("\n## Steady sounds, 3 s: onsets found (right: one at the start, then none)\n")
    print("| signal | " + " | ".join(detectors) + " |")
    print("|---|" + "---|" * len(detectors))
    for name, x in steady.items():
        print(f"| {name} | " + " | ".join(str(np.asarray(f(x, sr)).size) for f in detectors.values()) + " |")

    print("\n## Beats: F (mir_eval, 70 ms); the causal tracker also after the first 8 beats\n")
    cols = ["corob file (track_beats)", "corob live (aubio tempo)", "live after 8 beats"]
    if not args.no_librosa:
        cols.append("librosa beat_track")
    beat_files = [p for p in pieces if p.beats_s or p.name in ("silence", "noise")]
    ext = external_beats(args.external_python, [Path(args.cache) / p.wav for p in beat_files]) \
        if args.external_python else {}
    cols += list(ext)
    print("| file | steady beat | " + " | ".join(cols) + " | live wait max (ms) |")
    print("|---|---|" + "---|" * (len(cols) + 1))
    for p in pieces:
        if not p.beats_s and p.name not in ("silence", "noise"):
            continue
        x, sr = realset.read_audio(Path(args.cache) / p.wav)
        t = time.perf_counter()
        fb = track_beats(x, sr)
        live, waits = hop_by_hop(LiveBeatTracker(sr), x, sr)
        if not p.beats_s:
            cells = [f"{fb.size} beats", f"{live.size} beats", "-"]
            if not args.no_librosa:
                cells.append(f"{_librosa_beats(x, sr).size} beats")
            cells += [f"{len(v[str(Path(args.cache) / p.wav)])} beats" if not isinstance(v[str(Path(args.cache) / p.wav)], str)
                      else "-" for v in ext.values()]
        else:
            after = p.beats_s[7]
            cells = [f"{beat_f(p.beats_s, fb):.2f}", f"{beat_f(p.beats_s, live):.2f}",
                     f"{beat_f(p.beats_s, live, after):.2f}"]
            if not args.no_librosa:
                cells.append(f"{beat_f(p.beats_s, _librosa_beats(x, sr)):.2f}")
            for v in ext.values():
                got = v[str(Path(args.cache) / p.wav)]
                cells.append("-" if isinstance(got, str) else f"{beat_f(p.beats_s, got):.2f}")
        wait = 1e3 * max(waits, default=0.0)
        print(f"| {p.name} | {'yes' if p.steady_beat else 'no'} | " + " | ".join(cells) + f" | {wait:.1f} |")
        del t

    if args.lock:
        print("\n## The robot on pop grooves: PLV of gait events against the true beats after 8 beats\n")
        print("| groove | preset (T0) | --events beats: PLV (n:m lock) | --events onsets: PLV (n:m lock) |")
        print("|---|---|---|---|")
        for bpm, preset in ((100, None), (206, None), (100, "N2-3"), (100, "S1-4"), (100, "S5-4"), (110, "S5-4")):
            piece = musicset.pop_groove(Path(args.cache), bpm)
            wav = Path(args.cache) / piece.wav
            b = robot_lock(wav, piece.beats_s, "beats", preset)
            o = robot_lock(wav, piece.beats_s, "onsets", preset)
            print(f"| pop {bpm} bpm | {b[2]} ({b[3]:.3f} s) | {b[0]:.2f} ({b[1]}) | {o[0]:.2f} ({o[1]}) |", flush=True)


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
