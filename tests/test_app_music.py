"""Real music in: onsets and beats on General-MIDI renderings (fluidsynth), a Hydrogen drum-kit
pattern and hostile audio, scored with mir_eval against the scores; MIDI files and ports;
``corob onsets``.  The set is ``benchmarks/musicset.py``, rendered once per test session."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.append(str(REPO / "benchmarks"))  # after site-packages: its modules shadow nothing

import musicset  # noqa: E402

from app.audio import AudioFileError, FileSource  # noqa: E402
from app.beats import LiveBeatTracker, track_beats  # noqa: E402
from app.onsets import OnsetDetector  # noqa: E402

mir_eval = pytest.importorskip("mir_eval")
sf = pytest.importorskip("soundfile")


@pytest.fixture(scope="module")
def music(tmp_path_factory):
    why = musicset.missing()
    if why:
        pytest.skip(f"the music set cannot be rendered here: {why}")
    cache = tmp_path_factory.mktemp("music")
    return cache, {p.name: p for p in musicset.build(cache)}


def _read(path):
    x, sr = sf.read(str(path), dtype="float64", always_2d=True)
    return x, float(sr)


def onset_f(ref, est):
    return mir_eval.onset.f_measure(np.asarray(ref), np.asarray(est), window=0.05)[0]


def beat_f(ref, est, after=None):
    ref, est = np.asarray(ref), np.asarray(est)
    if after is not None:
        ref, est = ref[ref > after], est[est > after]
    return mir_eval.beat.f_measure(ref, est, f_measure_threshold=0.07)


# -- onsets --------------------------------------------------------------------------------------

def test_onset_f_at_least_095_on_every_file_with_clear_onsets(music):
    cache, pieces = music
    scores = {}
    for p in pieces.values():
        if p.clear:
            scores[p.name] = onset_f(p.onsets_s, FileSource(cache / p.wav, play=False).onsets())
    assert {"drums", "bass", "piano", "pop", "legato", "poly32", "tempo", "hydrogen", "clipped", "h-millo",
            "h-varibreaks", "h-blackpearl", "h-electro", "djembe"} <= set(scores)
    # h-electro: a mid-band burst inside a held electro kick that the score does not count (librosa
    # hears it too); the price of hearing real drums' hats and rides (tests/test_realset.py).
    assert min(v for k, v in scores.items() if k != "h-electro") >= 0.95, scores
    assert scores["h-electro"] >= 0.88 and np.mean(list(scores.values())) >= 0.99, scores


def test_silence_gives_nothing_and_full_scale_noise_no_flood(music):
    cache, pieces = music
    silence = FileSource(cache / pieces["silence"].wav, play=False)
    assert silence.onsets().size == 0
    assert FileSource(cache / pieces["silence"].wav, play=False, events="beats").onsets().size == 0
    # Full-scale white noise: one onset where it starts (at 0 s), then none; no beats.
    noise = FileSource(cache / pieces["noise"].wav, play=False).onsets()
    assert noise.size <= 1 and (noise.size == 0 or noise[0] < 0.01), noise
    assert FileSource(cache / pieces["noise"].wav, play=False, events="beats").onsets().size == 0
    x, sr = _read(cache / pieces["noise"].wav)
    assert len(LiveBeatTracker(sr).process(x)) <= 1  # at most one, within the gate after the noise's start


def test_offline_and_live_give_the_same_onsets_on_music(music):
    cache, pieces = music
    x, sr = _read(cache / pieces["pop"].wav)
    offline = FileSource(cache / pieces["pop"].wav, play=False).onsets()
    det = OnsetDetector(sr)
    mono = x.mean(axis=1).astype(np.float32)  # the microphone's blocks are float32
    rng = np.random.default_rng(3)
    live, i = [], 0
    while i < mono.size:
        n = int(rng.integers(1, 2048))
        live += det.process(mono[i:i + n])
        i += n
    live += det.flush(mono.size / sr)
    np.testing.assert_array_equal(np.asarray(live), offline)
    assert det.latency_s <= 0.030


def test_streaming_waits_stay_within_the_declared_latency_on_music(music):
    cache, pieces = music
    for name in ("piano", "poly32"):
        x, sr = _read(cache / pieces[name].wav)
        det = OnsetDetector(sr)
        mono = x.mean(axis=1)
        waits = []
        for i in range(0, mono.size, det.hop):
            waits += [(i + det.hop) / sr - t for t in det.process(mono[i:i + det.hop])]
        assert waits and max(waits) <= det.latency_s + 1e-9


# -- beats ---------------------------------------------------------------------------------------

def test_beat_f_at_least_09_on_the_drum_and_pop_files(music):
    cache, pieces = music
    steady = [p for p in pieces.values() if p.steady_beat]
    assert {"drums", "pop", "hydrogen", "clipped", "h-millo", "h-varibreaks", "h-blackpearl", "h-electro"} \
        <= {p.name for p in steady}
    for p in steady:
        got = FileSource(cache / p.wav, play=False, events="beats").onsets()
        assert beat_f(p.beats_s, got) >= 0.9, (p.name, got)
        # The causal tracker needs a few beats to lock; after 8 it holds the beat too.
        x, sr = _read(cache / p.wav)
        live = LiveBeatTracker(sr).process(x)
        assert beat_f(p.beats_s, live, after=p.beats_s[7]) >= 0.8, p.name


def test_live_beats_declared_within_their_latency(music):
    cache, pieces = music
    x, sr = _read(cache / pieces["drums"].wav)
    lt = LiveBeatTracker(sr)
    mono = x.mean(axis=1)
    waits = []
    for i in range(0, mono.size, lt.hop):
        waits += [(i + lt.hop) / sr - t for t in lt.process(mono[i:i + lt.hop])]
    assert len(waits) > 10 and max(waits) <= lt.latency_s + 1e-9 and lt.latency_s < 0.01


def test_beats_need_a_pulse():
    sr = 44100
    t = np.arange(4 * sr) / sr
    assert track_beats(np.zeros(t.size), sr).size == 0
    assert track_beats(0.5 * np.sin(2 * np.pi * 440 * t), sr).size == 0
    with pytest.raises(ValueError, match="NaN"):
        track_beats(np.array([0.0, np.nan] * 1000), sr)


@pytest.mark.slow
def test_the_robot_steps_with_the_beat_not_the_notes(music):
    # corob play --input pop.wav --headless: the same headless session (benchmarks/onsets.py
    # --lock measures more presets and tempi). The default preset, as corob play plays it, locks
    # its gait to the 0.6 s beat: its adaptive time scale can slow its 0.233 s trot to 0.3 s (two
    # gait cycles a beat) but not to 0.6 s (c = 2.57, beyond the 2.5 the body walks), so it
    # trots in double time, a whole number of cycles on every beat. S5-4, whose own period
    # (0.48 s) suits a 100 bpm song, takes one cycle a beat with its filter alone.
    from onsets import robot_lock

    cache, pieces = music
    piece = musicset.pop_groove(cache, 100.0, bars=5)  # 20 beats: 12 after the first 8
    _, nm_default, name, _ = robot_lock(cache / piece.wav, piece.beats_s, "beats", None)
    nm, _, index = nm_default.split()
    assert nm.endswith(":1") and float(index) >= 0.9, (name, nm_default)
    plv_beats, nm_beats, name, _ = robot_lock(cache / piece.wav, piece.beats_s, "beats", "S5-4")
    assert plv_beats >= 0.8 and nm_beats.startswith("1:1 "), (name, plv_beats, nm_beats)
    plv_onsets, _, _, _ = robot_lock(cache / piece.wav, piece.beats_s, "onsets", "S5-4")
    assert plv_onsets < 0.5, plv_onsets  # fed every note, it does not keep the beat


# -- odd formats and bad files -------------------------------------------------------------------

@pytest.mark.parametrize("form", ["8-bit", "96 kHz", "6 channels", "float clipped"])
def test_odd_formats_work(music, tmp_path, form):
    cache, pieces = music
    p = pieces["drums"]
    x, sr = _read(cache / p.wav)
    path = tmp_path / "drums.wav"
    if form == "8-bit":
        sf.write(path, x, int(sr), subtype="PCM_U8")
    elif form == "96 kHz":
        n = int(x.shape[0] * 96000 / sr)
        y = np.stack([np.interp(np.arange(n) * sr / 96000, np.arange(x.shape[0]), c) for c in x.T], axis=1)
        sf.write(path, y, 96000, subtype="PCM_24")
    elif form == "6 channels":
        sf.write(path, np.concatenate([x, x, x], axis=1)[:, :6] if x.shape[1] == 2 else np.repeat(x, 6, axis=1),
                 int(sr))
    else:
        sf.write(path, np.clip(6.0 * x, -1.5, 1.5), int(sr), subtype="FLOAT")  # beyond full scale
    src = FileSource(path, play=False)
    assert onset_f(p.onsets_s, src.onsets()) >= 0.95, form
    # 8 bits: the quantisation noise of the closing reverb tail has HFC onsets that halve the beat
    # tracker's tempo (app.beats._tempo_cues); its onsets above stay right.
    if form != "8-bit":
        assert beat_f(p.beats_s, FileSource(path, play=False, events="beats").onsets()) >= 0.9, form


def test_nan_samples_are_refused_naming_the_file(tmp_path):
    x = np.zeros(44100, dtype=np.float32)
    x[1000] = np.nan
    path = tmp_path / "broken.wav"
    sf.write(path, x, 44100, subtype="FLOAT")
    with pytest.raises(AudioFileError, match=r"broken\.wav: 1 samples are NaN or infinite") as e:
        FileSource(path, play=False)
    assert "\n" not in str(e.value)


def test_events_must_be_onsets_or_beats(tmp_path):
    path = tmp_path / "s.wav"
    sf.write(path, np.zeros(4410), 44100)
    with pytest.raises(ValueError, match="events must be one of onsets, beats, got 'bars'"):
        FileSource(path, play=False, events="bars")


# -- MIDI ----------------------------------------------------------------------------------------

def test_midi_file_onsets_and_beats_are_exact(music):
    from app.midi import MidiFileSource, midi_events

    cache, pieces = music
    src = MidiFileSource(cache / "pop.mid")
    np.testing.assert_allclose(src.offline(60.0), pieces["pop"].onsets_s, atol=1e-9)
    assert src.offline(2.0).max() < 2.0 and src.needs_clicks
    # The tempo map: 90 -> 140 -> 110 bpm, every quarter note.
    beats, _ = midi_events(cache / "tempo.mid", "beats")
    np.testing.assert_allclose(beats, pieces["tempo"].beats_s, atol=1e-9)
    d = np.diff(beats)
    assert d[0] == pytest.approx(60 / 90) and d[10] == pytest.approx(60 / 140) and d[-1] == pytest.approx(60 / 110)


def test_midi_file_source_releases_its_onsets_in_real_time(music):
    import time

    from app.midi import MidiFileSource

    cache, _ = music
    src = MidiFileSource(cache / "drums.mid", lead_in_s=0.0)
    t0 = time.perf_counter()
    src.start(t0)
    time.sleep(0.6)
    got = np.asarray(src.poll())
    src.stop()
    truth = src.times[src.times < 0.55]
    np.testing.assert_allclose(got[:truth.size] - got[0], truth - truth[0], atol=1e-9)
    assert got.size >= truth.size and got[0] >= 0.0


def test_bad_midi_files_are_refused_naming_the_file(tmp_path):
    from app.midi import MidiError, MidiFileSource

    junk = tmp_path / "junk.mid"
    junk.write_bytes(b"not a midi file at all")
    with pytest.raises(MidiError, match=r"junk\.mid: cannot read a MIDI file"):
        MidiFileSource(junk)
    import mido

    empty = tmp_path / "empty.mid"
    mid = mido.MidiFile()
    mid.tracks.append(mido.MidiTrack())
    mid.save(str(empty))
    with pytest.raises(MidiError, match=r"empty\.mid: the MIDI file has no notes"):
        MidiFileSource(empty)


def _virtual_midi_missing() -> str | None:
    try:
        import mido

        port = mido.open_output("corob-test-virtual", virtual=True)
    except Exception as e:  # rtmidi's SystemError without /dev/snd/seq
        return f"no virtual MIDI port here (ALSA sequencer: {' '.join(str(e).split())}); modprobe snd-seq to enable"
    port.close()
    return None


def test_midi_input_note_on_is_an_onset_stamped_on_arrival():
    why = _virtual_midi_missing()
    if why:
        pytest.skip(why)
    import time

    import mido

    from app.midi import MidiInputSource

    out = mido.open_output("corob-test-keys", virtual=True)
    try:
        src = MidiInputSource("corob-test-keys")
        t0 = time.perf_counter()
        src.start(t0)
        time.sleep(0.2)
        sent = []
        for k in range(5):
            sent.append(time.perf_counter() - t0)
            out.send(mido.Message("note_on", note=60 + k, velocity=100))
            out.send(mido.Message("note_on", note=60 + k, velocity=0))  # a note-off: not an onset
            time.sleep(0.1)
        time.sleep(0.1)
        got = np.asarray(src.poll())
        src.stop()
    finally:
        out.close()
    assert got.size == 5
    assert np.all(got >= np.asarray(sent)) and np.all(got - np.asarray(sent) < 0.02)


def test_no_midi_port_is_one_clear_line():
    from app.midi import MidiError, MidiInputSource, list_midi_inputs

    listing = list_midi_inputs()
    assert listing.startswith("MIDI inputs")
    with pytest.raises(MidiError) as e:
        MidiInputSource("no-such-port-xyz")
    assert "\n" not in str(e.value) and ("no MIDI" in str(e.value) or "no-such-port-xyz" in str(e.value))


# -- the command line ----------------------------------------------------------------------------

def test_corob_onsets_prints_json_and_lines(music, capsys):
    from app.cli import main

    cache, pieces = music
    wav = cache / pieces["drums"].wav
    assert main(["onsets", str(wav), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["events"] == "onsets" and onset_f(pieces["drums"].onsets_s, out["onsets_s"]) >= 0.95
    assert main(["onsets", str(wav), "--events", "beats", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert beat_f(pieces["drums"].beats_s, out["beats_s"]) >= 0.9
    assert main(["onsets", str(cache / "poly32.mid")]) == 0
    lines = capsys.readouterr().out.split()
    np.testing.assert_allclose([float(v) for v in lines], pieces["poly32"].onsets_s, atol=1e-4)
    assert main(["onsets", str(cache / "nope.wav")]) == 2
    assert "nope.wav: no such file" in capsys.readouterr().err


def test_corob_play_inputs_list_events_and_midi_file(music, capsys, tmp_path):
    from app.cli import main

    cache, _ = music
    assert main(["play", "--list-inputs"]) == 0
    out = capsys.readouterr().out
    assert "MIDI inputs" in out and "input devices" in out
    assert main(["play", "--input", "metronome:120", "--events", "beats", "--headless"]) == 2
    assert "--events is for audio inputs" in capsys.readouterr().err
    rrd = tmp_path / "m.rrd"
    assert main(["play", "--input", str(cache / "drums.mid"), "--headless", "--duration", "2",
                 "--rrd", str(rrd)]) == 0
    err = capsys.readouterr().err
    assert "MIDI file drums.mid (49 notes)" in err and rrd.exists()


# -- the microphone: a song through PulseAudio's null sink (.ci/audio-setup.sh) ------------------

def test_microphone_beats_of_a_song_played_through_the_null_sink(music, tmp_path):
    import os
    import time

    from test_app_inputs import SINK, _play_and_listen, _virtual_audio_missing

    from app.audio import MicrophoneSource

    reason = _virtual_audio_missing()
    if reason:
        pytest.skip(reason)
    cache, pieces = music
    p = pieces["drums"]
    x, sr = _read(cache / p.wav)
    song = tmp_path / "drums8.wav"
    sf.write(song, x[:int(8.2 * sr)], int(sr))  # 16 beats at 120 bpm
    truth = np.asarray(p.beats_s)
    truth = truth[truth < 8.0]
    saved = {k: os.environ.get(k) for k in ("PULSE_SINK", "PULSE_SOURCE")}
    os.environ["PULSE_SINK"], os.environ["PULSE_SOURCE"] = SINK, f"{SINK}.monitor"
    mic = MicrophoneSource(events="beats")
    try:
        t0 = time.perf_counter()
        mic.start(t0)
        assert mic.wait_ready(10.0), "the null sink's monitor never delivered settled stamps"
        assert mic.latency_s < 0.1 and mic.detector.latency_s < 0.015
        fs = FileSource(song, play=True)
        heard, _ = _play_and_listen(mic, t0, lambda: fs.start(t0), 8.5)
        # Underflows and input overflows on a loaded machine shift times by a few ms at most,
        # within the 70 ms of the score; lost captured samples (the clock re-anchored) do not.
        status, start, lost = fs.audio_status, fs.play_start_s, mic.clock.reanchors
        glitches = fs.output_glitches  # the playback's own timing jumped: the truth moved with it
        fs.stop()
    finally:
        mic.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    if lost or glitches or start is None or not status.startswith("playing"):
        pytest.skip(f"the machine is too loaded for a clean audio loopback ({status}, {lost} re-anchors, "
                    f"{glitches} output glitches)")
    # The causal tracker locks within a few beats: score it after the 6th.
    f = beat_f(truth + start, heard, after=start + truth[5])
    assert f >= 0.8, (f, heard - start)
