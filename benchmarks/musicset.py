"""The music evaluation set: MIDI written here, rendered with fluidsynth and a General-MIDI
soundfont, plus a pattern assembled from Hydrogen drum-kit samples and a few hostile signals.

Ground truth comes from the score, not from any detector: the onsets are the note-on times
(notes struck together are one onset), the beats every quarter note of the MIDI's tempo map.
Needs the Debian packages ``fluidsynth``, ``fluid-soundfont-gm`` and ``hydrogen-drumkits``
(``./dev`` installs them) and the Python package ``mido``.  Files are made once per cache
directory (:func:`build`); ``python benchmarks/musicset.py DIR`` writes the set to DIR.

Each :class:`Piece` says whether its onsets are *clear* (struck notes and drums: the bar
F >= 0.95 applies) and whether its beat is *steady* (drums and pop: beat F >= 0.9).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

SR = 44100
SOUNDFONT = Path("/usr/share/sounds/sf2/FluidR3_GM.sf2")
DRUMKITS = Path("/usr/share/hydrogen/data/drumkits")
TPB = 480  # ticks per quarter note

# General MIDI drum keys (channel 10)
KICK, SNARE, HAT, OPEN_HAT, CLAVE, HI_CONGA, LO_CONGA, RIDE = 36, 38, 42, 46, 75, 62, 64, 51


@dataclass(frozen=True)
class Piece:
    name: str
    kind: str  #: what it holds, for the table
    clear: bool  #: clear onsets: the F >= 0.95 bar applies
    steady_beat: bool  #: a drum or pop beat: the beat F >= 0.9 bar applies
    onsets_s: tuple  #: true onsets
    beats_s: tuple  #: true beats (empty: no beat)
    wav: str  #: file name in the cache directory


def missing() -> str | None:
    """Why the set cannot be built here (None: it can)."""
    if shutil.which("fluidsynth") is None:
        return "fluidsynth is not installed (apt install fluidsynth)"
    if not SOUNDFONT.exists():
        return f"no GM soundfont at {SOUNDFONT} (apt install fluid-soundfont-gm)"
    needed = [DRUMKITS / "ColomboAcousticDrumkit" / f for f in _COLOMBO] \
        + [DRUMKITS / kit / f for _, kit, *files, _ in KITS for f in files] \
        + [DRUMKITS / "circAfrique v4" / f"Djembe1 {n}.wav" for n in ("Bass", "Tone", "Slap")]
    absent = [str(p) for p in needed if not p.exists()]
    if absent:
        return f"Hydrogen drum-kit samples missing ({absent[0]}{' and more' if len(absent) > 1 else ''}; " \
               f"apt install hydrogen-drumkits)"
    try:
        import mido  # noqa: F401
    except ImportError:
        return "mido is not installed (pip install mido)"
    return None


# -- scores ------------------------------------------------------------------------------------
# A score is a list of (beat, channel, program, key, velocity, length in beats); channel 9 is drums.

def _drums(bars, *, fill_every=4, start_beat=0.0):
    notes = []
    for b in range(bars):
        o = start_beat + 4 * b
        for e in range(8):
            notes.append((o + e / 2, 9, 0, HAT, 70 if e % 2 else 95, 0.25))
        notes += [(o, 9, 0, KICK, 110, 0.25), (o + 2.5, 9, 0, KICK, 100, 0.25), (o + 2, 9, 0, KICK, 105, 0.25),
                  (o + 1, 9, 0, SNARE, 110, 0.25), (o + 3, 9, 0, SNARE, 112, 0.25)]
        if fill_every and b % fill_every == fill_every - 1:
            notes.append((o + 3.75, 9, 0, SNARE, 80, 0.25))
    return notes


def _bass(bars, roots=(40, 45, 43, 38)):
    notes = []
    for b in range(bars):
        r = roots[b % len(roots)]
        for i, (beat, k) in enumerate([(0, r), (1.5, r), (2, r + 7), (3, r + 12), (3.5, r + 7)]):
            notes.append((4 * b + beat, 1, 33, k, 100, 0.45))
    return notes


def _chords(bars, roots=(64, 69, 67, 62), at=(0, 1, 2, 3, 3.5)):
    notes = []
    for b in range(bars):
        r = roots[b % len(roots)]
        for beat in at:
            for k in (r - 12, r - 8, r - 5):
                notes.append((4 * b + beat, 0, 0, k, 80, 0.4))
    return notes


_MELODY = [(0, 72, 1), (1, 74, 0.5), (1.5, 76, 0.5), (2, 79, 1), (3, 77, 0.5), (3.5, 76, 0.5), (4, 74, 1.5),
           (5.5, 72, 0.5), (6, 71, 1), (7, 72, 1), (8, 76, 0.75), (8.75, 74, 0.25), (9, 72, 1), (10, 69, 0.5),
           (10.5, 71, 0.5), (11, 72, 0.5), (11.5, 74, 0.5), (12, 76, 2), (14, 74, 1), (15, 72, 1)]


def _piano(velocity=(60, 110), legato=1.0, repeat=2, program=0, seed=0):
    rng = np.random.default_rng(seed)
    notes = []
    for r in range(repeat):
        for beat, key, length in _MELODY:
            v = int(rng.integers(*velocity))
            notes.append((16 * r + beat, 0, program, key, v, length * legato))
            if beat % 2 == 0:  # a left-hand note on every other beat
                notes.append((16 * r + beat, 0, program, key - 24, max(20, v - 20), 2 * legato))
    return notes


def _poly32(cycles):
    """Clave on 3 against congas on 2 in every cycle of 2 beats."""
    notes = []
    for c in range(cycles):
        for i in range(3):
            notes.append((2 * c + 2 * i / 3, 9, 0, CLAVE, 100, 0.1))
        for i in range(2):
            notes.append((2 * c + i, 9, 0, LO_CONGA if i == 0 else HI_CONGA, 105, 0.1))
    return notes


def _write_midi(path, notes, tempos, *, end_beat):
    """``tempos``: [(beat, bpm)], the first at beat 0."""
    import mido

    mid = mido.MidiFile(ticks_per_beat=TPB)
    track = mido.MidiTrack()
    mid.tracks.append(track)
    events = [(int(round(b * TPB)), 0, mido.MetaMessage("set_tempo", tempo=mido.bpm2tempo(bpm)))
              for b, bpm in tempos]
    programs = {}
    for beat, ch, prog, key, vel, length in notes:
        programs.setdefault(ch, prog)
        on, off = int(round(beat * TPB)), int(round((beat + length) * TPB))
        events.append((on, 2, mido.Message("note_on", channel=ch, note=key, velocity=vel)))
        events.append((off, 1, mido.Message("note_off", channel=ch, note=key, velocity=0)))
    for ch, prog in programs.items():
        if ch != 9:
            events.append((0, -1, mido.Message("program_change", channel=ch, program=prog)))
    events.append((int(round(end_beat * TPB)), 3, mido.MetaMessage("end_of_track")))
    events.sort(key=lambda e: (e[0], e[1]))
    now = 0
    for tick, _, msg in events:
        track.append(msg.copy(time=tick - now))
        now = tick
    mid.save(str(path))
    return mid


def midi_truth(path) -> tuple[np.ndarray, np.ndarray]:
    """(onsets, beats) in seconds of a MIDI file: note-ons (velocity > 0; notes within 10 ms are
    one onset) and every quarter note of its tempo map up to the last note-on."""
    import mido

    mid = mido.MidiFile(str(path))
    t, on = 0.0, []
    tempo_at = [(0, 0.0, 500000)]  # (tick, seconds, tempo) at each tempo change
    tick = 0
    for msg in mido.merge_tracks(mid.tracks):
        if msg.time:
            t += mido.tick2second(msg.time, mid.ticks_per_beat, tempo_at[-1][2])
            tick += msg.time
        if msg.type == "set_tempo":
            tempo_at.append((tick, t, msg.tempo))
        elif msg.type == "note_on" and msg.velocity > 0:
            on.append(t)
    onsets = _merge(np.asarray(on), 0.010)
    beats = []
    b, k = 0.0, 0
    last = onsets[-1] if onsets.size else 0.0
    while True:
        bt = k * mid.ticks_per_beat
        seg = max(i for i, (tk, _, _) in enumerate(tempo_at) if tk <= bt)
        tk, ts, tempo = tempo_at[seg]
        b = ts + mido.tick2second(bt - tk, mid.ticks_per_beat, tempo)
        if b > last + 1e-6:
            break
        beats.append(b)
        k += 1
    return onsets, np.asarray(beats)


def _merge(t, within):
    t = np.sort(t)
    if t.size == 0:
        return t
    keep = [t[0]]
    for x in t[1:]:
        if x - keep[-1] > within:
            keep.append(x)
    return np.asarray(keep)


def _render(mid_path, wav_path, gain=0.5):
    subprocess.run(["fluidsynth", "-ni", "-q", "-g", str(gain), "-r", str(SR), "-F", str(wav_path),
                    str(SOUNDFONT), str(mid_path)], check=True, capture_output=True, timeout=120)
    import soundfile

    x, sr = soundfile.read(str(wav_path), dtype="float32", always_2d=True)
    return x, sr


def _save(path, x, sr=SR, subtype="PCM_16"):
    import soundfile

    soundfile.write(str(path), np.clip(x, -1, 1) if subtype.startswith("PCM") else x, sr, subtype=subtype)


def _sample(path):
    """A Hydrogen sample, mono float, and its attack (first sample above 5 % of the peak)."""
    import soundfile

    x, sr = soundfile.read(str(path), dtype="float64", always_2d=True)
    x = x.mean(axis=1)
    if sr != SR:  # linear resampling is enough for a drum hit's timing
        n = int(round(x.size * SR / sr))
        x = np.interp(np.arange(n) * sr / SR, np.arange(x.size), x)
    attack = int(np.argmax(np.abs(x) > 0.05 * np.abs(x).max()))
    return x, attack


_COLOMBO = ("bassdrum-4mics-br-stereo-normal3.flac", "snare-opaque-normal-mic-normal_shot2.flac", "hihat-closed-1.flac")


def _hydrogen(path_wav, bpm=110.0, bars=6, kit="ColomboAcousticDrumkit", sounds=_COLOMBO):
    """A rock pattern from a Hydrogen kit's samples (kick, snare, a hat or ride on eighths)."""
    kick, snare, hat = (_sample(DRUMKITS / kit / f) for f in sounds)
    q = 60.0 / bpm
    lead = 0.3
    hits = []
    for b in range(bars):
        o = lead + 4 * b * q
        for e in range(8):
            hits.append((o + e * q / 2, hat, 0.35))
        hits += [(o, kick, 1.0), (o + 2.5 * q, kick, 0.8), (o + q, snare, 0.9), (o + 3 * q, snare, 0.9)]
    return _assemble(path_wav, hits, lead + 4 * bars * q + 1.0), lead + np.arange(4 * bars) * q


def _djembe(path_wav, bpm=100.0, bars=6):
    """A djembe pattern (bass, tone, slap on a 16th grid) from Hydrogen's circAfrique kit."""
    kit = DRUMKITS / "circAfrique v4"
    bass, tone, slap = (_sample(kit / f"Djembe1 {n}.wav") for n in ("Bass", "Tone", "Slap"))
    q = 60.0 / bpm
    lead = 0.3
    cell = [(0, bass, 1.0), (0.75, tone, 0.7), (1.0, tone, 0.7), (1.5, slap, 0.9), (2.0, bass, 1.0),
            (2.5, tone, 0.7), (3.0, slap, 0.9), (3.5, slap, 0.8)]
    hits = [(lead + (4 * b + t) * q, s, g) for b in range(bars) for t, s, g in cell]
    return _assemble(path_wav, hits, lead + 4 * bars * q + 1.0), lead + np.arange(4 * bars) * q


def _assemble(path_wav, hits, end_s):
    """Mix (time, (sample, attack), gain) hits, each attack on its time; returns the true onsets."""
    x = np.zeros(int(end_s * SR))
    for t, (s, attack), g in hits:
        i = int(round(t * SR)) - attack
        seg = s[:x.size - i]
        x[i:i + seg.size] += g * seg
    x *= 0.7 / np.abs(x).max()
    _save(path_wav, x)
    return _merge(np.asarray([h[0] for h in hits]), 0.010)


#: Other Hydrogen kits, a check against tuning to one kit: (name, kit, kick, snare, hat or ride, bpm)
KITS = [
    ("h-millo", "Millo-Drums_v.1", "bd1.flac", "snare1.flac", "closehihat3.flac", 95.0),
    ("h-varibreaks", "VariBreaks", "VP Kick 1.flac", "VP Snare 1.flac", "VP Hat 1 Cl.flac", 128.0),
    ("h-blackpearl", "The Black Pearl 1.0", "PearlKick-Med.wav", "PearlSnare-Med.wav", "PaisteRide-Med.wav", 105.0),
    ("h-electro", "HardElectro1", "PowR_BD_1.flac", "PowR_SN_1.flac", "PowR_HH_1.flac", 124.0),
]


POP_BPM = 100.0


def _pieces():
    """(name, kind, clear, steady, score, tempos, end_beat, gain)"""
    return [
        ("drums", "GM drum kit, rock beat from t = 0, 120 bpm", True, True, _drums(6), [(0, 120)], 24, 0.6),
        ("bass", "fingered bass line, 110 bpm", True, False, _bass(5), [(0, 110)], 20, 0.8),
        ("piano", "solo piano melody and left hand, 90 bpm", True, False, _piano(), [(0, 90)], 32, 0.6),
        ("pop", f"drums, bass, piano stabs, {POP_BPM:g} bpm", True, True,
         _drums(6) + _bass(6) + _chords(6), [(0, POP_BPM)], 24, 0.4),
        ("skank", "the pop groove with off-beat piano stabs instead", True, False,
         _drums(6) + _bass(6) + _chords(6, at=(0.5, 1.5, 2.5, 3.5)), [(0, POP_BPM)], 24, 0.4),
        ("legato", "soft legato piano (velocity 25-45)", True, False, _piano((25, 45), 1.05, seed=1),
         [(0, 80)], 32, 0.7),
        ("strings", "legato strings (slow attacks)", False, False, _piano((50, 80), 1.0, 1, program=48, seed=2),
         [(0, 80)], 16, 0.7),
        ("poly32", "3:2 clave against congas, 2 beats = 1.2 s", True, False, _poly32(10), [(0, 100)], 20, 0.7),
        ("tempo", "drums, 90 -> 140 -> 110 bpm", True, False, _drums(6, fill_every=0),
         [(0, 90), (8, 140), (16, 110)], 24, 0.6),
    ]


def pop_groove(cache: Path, bpm: float, bars: int = 8) -> Piece:
    """The pop groove (drums, bass, piano) at ``bpm``, rendered into ``cache`` (once)."""
    why = missing()
    if why:
        raise RuntimeError(why)
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    name = f"pop{bpm:g}" + ("" if bars == 8 else f"-{bars}bars")
    mid, wav = cache / f"{name}.mid", cache / f"{name}.wav"
    if not wav.exists():
        _write_midi(mid, _drums(bars) + _bass(bars) + _chords(bars), [(0, bpm)], end_beat=4 * bars + 2)
        _render(mid, wav, 0.4)
    on, beats = midi_truth(mid)
    return Piece(name, f"drums, bass, piano, {bpm:g} bpm", True, True, tuple(on), tuple(beats), wav.name)


def build(cache: Path) -> list[Piece]:
    """Make the set in ``cache`` (once) and return its pieces.  Raises RuntimeError with the
    reason when a tool is missing (see :func:`missing`)."""
    why = missing()
    if why:
        raise RuntimeError(why)
    cache = Path(cache)
    cache.mkdir(parents=True, exist_ok=True)
    index = cache / "index.json"
    if index.exists():
        return [Piece(**{**d, "onsets_s": tuple(d["onsets_s"]), "beats_s": tuple(d["beats_s"])})
                for d in json.loads(index.read_text())]
    out = []
    rng = np.random.default_rng(12)
    pop_x = None
    for name, kind, clear, steady, notes, tempos, end_beat, gain in _pieces():
        mid = cache / f"{name}.mid"
        _write_midi(mid, notes, tempos, end_beat=end_beat + 2)
        x, sr = _render(mid, cache / f"{name}.wav", gain)
        on, beats = midi_truth(mid)
        if name == "pop":
            pop_x = x
        out.append(Piece(name, kind, clear, steady, tuple(on), tuple(beats) if steady or name in ("tempo", "skank") else (),
                         f"{name}.wav"))
    on, beats = _hydrogen(cache / "hydrogen.wav")
    out.append(Piece("hydrogen", "Hydrogen acoustic kit samples, rock pattern, 110 bpm", True, True,
                     tuple(on), tuple(beats), "hydrogen.wav"))
    for name, kit, kick, snare, hat, bpm in KITS:
        on, beats = _hydrogen(cache / f"{name}.wav", bpm, kit=kit, sounds=(kick, snare, hat))
        out.append(Piece(name, f"Hydrogen {kit}, rock pattern, {bpm:g} bpm", True, True, tuple(on), tuple(beats),
                         f"{name}.wav"))
    on, beats = _djembe(cache / "djembe.wav")
    out.append(Piece("djembe", "Hydrogen circAfrique djembe (bass, tone, slap), 100 bpm", True, False,
                     tuple(on), tuple(beats), "djembe.wav"))
    pop = next(p for p in out if p.name == "pop")
    _save(cache / "clipped.wav", np.clip(pop_x * 8.0, -1, 1))
    out.append(Piece("clipped", "the pop groove x 8, hard-clipped", True, True, pop.onsets_s, pop.beats_s,
                     "clipped.wav"))
    _save(cache / "silence.wav", np.zeros((5 * SR, 1)))
    out.append(Piece("silence", "5 s of digital silence", False, False, (), (), "silence.wav"))
    _save(cache / "noise.wav", rng.uniform(-1, 1, (5 * SR, 1)))
    out.append(Piece("noise", "5 s of full-scale white noise", False, False, (), (), "noise.wav"))
    index.write_text(json.dumps([p.__dict__ for p in out]))
    return out


if __name__ == "__main__":
    for p in build(Path(sys.argv[1] if len(sys.argv) > 1 else "musicset")):
        print(f"{p.name:10s} {len(p.onsets_s):4d} onsets {len(p.beats_s):4d} beats  {p.kind}")
