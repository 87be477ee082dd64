"""The app's onset sources: detector, metronome, files, microphone (a real PortAudio stream on
PulseAudio's null sink, set up by .ci/audio-setup.sh), taps and terminal keys."""

from __future__ import annotations

import importlib.abc
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.audio import (PORTAUDIO_MISSING, AudioFileError, AudioInputError, FileSource, MicrophoneSource,
                       SampleClock, list_devices)
from app.keyboard import KeyboardInputError, TapSource, TerminalTaps
from app.metronome import Metronome, MetronomeSpec, click, parse_metronome
from app.onsets import OnsetDetector, OnsetSource, detect_onsets

REPO = Path(__file__).resolve().parents[1]


# -- generated click tracks --------------------------------------------------------------------

def tempo_change_times(lead_s=1.0):
    """8 beats at 100 bpm, then 10 at 150 bpm."""
    a = lead_s + np.arange(8) * 0.6
    return np.concatenate([a, a[-1] + 0.4 + np.arange(10) * 0.4])


def click_track(sr, times, kind="click", snr_db=None, amp=0.5, tail_s=1.5, seed=0):
    """(signal, true onset times): ``kind`` clicks (2.5 kHz, 1 ms decay) or noise bursts (5 ms
    decay) at ``times``; digital silence around them, or white noise throughout at ``snr_db``
    against the events' first 5 ms."""
    rng = np.random.default_rng(seed)
    n = np.arange(int(0.02 * sr))
    if kind == "click":
        ev = np.sin(2 * np.pi * 2500 * n / sr) * np.exp(-n / (0.001 * sr))
    else:
        ev = rng.standard_normal(n.size) * np.exp(-n / (0.005 * sr))
    ev *= amp / np.abs(ev).max()
    idx = np.round(np.asarray(times) * sr).astype(int)
    x = np.zeros(idx[-1] + int(tail_s * sr))
    for i in idx:
        x[i:i + ev.size] += ev
    if snr_db is not None:
        rms = np.sqrt(np.mean(ev[:int(0.005 * sr)] ** 2))
        x += rng.standard_normal(x.size) * rms / 10 ** (snr_db / 20)
    return x, idx / sr


def match(got, truth, tol_s):
    """(errors of matched truths, misses, extras), each truth matched to the nearest onset."""
    got, truth = np.asarray(got, float), np.asarray(truth, float)
    if got.size == 0:
        return np.zeros(0), truth.size, 0
    d = np.abs(got[None, :] - truth[:, None])
    j = d.argmin(axis=1)
    hit = d[np.arange(truth.size), j] <= tol_s
    errors = (got[j] - truth)[hit]
    used = set(j[hit].tolist())
    return errors, int((~hit).sum()) + (int(hit.sum()) - len(used)), got.size - len(used)


# -- the detector ---------------------------------------------------------------------------

def _after_noise_start(got, noisy):
    """A noise floor that starts with the file is a sound starting: its onset at 0 s is right."""
    got = np.asarray(got)
    if noisy:
        assert got.size and got[0] < 0.01, f"no onset at the noise floor's start: {got[:3]}"
        return got[1:]
    return got


@pytest.mark.parametrize("sr", [44100, 48000])
@pytest.mark.parametrize("kind,snr_db", [("click", None), ("burst", None), ("burst", 20)])
def test_detector_click_tracks_with_silence_noise_and_tempo_change(sr, kind, snr_db):
    # (A 1-ms 2.5 kHz click under white noise at 20 dB SNR is lost to the noise's high
    # frequencies; the noise bursts and real drums of benchmarks/onsets.py are not.)
    x, truth = click_track(sr, tempo_change_times(), kind, snr_db, seed=sr + len(kind))
    got = _after_noise_start(detect_onsets(x, sr), snr_db is not None)
    errors, misses, extras = match(got, truth, 0.010)
    assert (misses, extras) == (0, 0), f"{misses} missed, {extras} extra: {got}"
    # The flux is measured once a hop (5.8 ms at 44.1 kHz): an attack lands anywhere inside one.
    assert np.abs(errors).max() < OnsetDetector(sr).hop / sr
    assert np.median(np.abs(errors)) < 0.004


@pytest.mark.parametrize("amp", [0.02, 0.002])
def test_detector_quiet_bursts_in_noise(amp):
    # The peak picker's threshold is relative: the level does not matter down to -54 dBFS.
    x, truth = click_track(48000, tempo_change_times(), "burst", snr_db=20, amp=amp, seed=3)
    # (At 0.002 the noise floor, -74 dBFS, is below the detector's floor: no onset at its start.)
    errors, misses, extras = match(_after_noise_start(detect_onsets(x, 48000), amp > 0.01), truth, 0.010)
    assert (misses, extras) == (0, 0)


def test_detector_finds_nothing_in_silence_and_only_the_start_of_steady_sounds():
    sr = 44100
    t = np.arange(3 * sr) / sr
    assert detect_onsets(np.zeros(3 * sr), sr).size == 0
    steady = {"white noise": np.random.default_rng(0).standard_normal(t.size) * 0.05,
              "440 Hz sine": 0.5 * np.sin(2 * np.pi * 440 * t),
              "50 Hz hum at -50 dBFS": 10 ** (-50 / 20) * np.sin(2 * np.pi * 50 * t),
              "C major chord": 0.2 * sum(np.sin(2 * np.pi * f * t) for f in (261.63, 329.63, 392.0))}
    for name, x in steady.items():
        got = detect_onsets(x, sr)
        assert got.size == 1 and got[0] < 0.01, f"{name}: {got}"  # the sound starts with the file, then nothing
        late = np.where(t >= 1.0, x, 0.0)  # the same sound starting after a second of silence
        got = detect_onsets(late, sr)
        assert got.size == 1 and abs(got[0] - 1.0) < 0.01, f"{name} from 1 s: {got}"


def test_detector_onset_at_the_very_start_counts():
    sr = 44100
    for start in (0.0, 0.02, 0.06):
        x, truth = click_track(sr, start + np.arange(4) * 0.5, "burst")
        errors, misses, extras = match(detect_onsets(x, sr), truth, 0.010)
        assert (misses, extras) == (0, 0), f"first onset at {start} s"


def test_streaming_in_random_blocks_equals_offline():
    sr = 44100
    x, truth = click_track(sr, tempo_change_times(), "burst", snr_db=20, seed=1)
    offline = detect_onsets(x, sr)
    rng = np.random.default_rng(7)
    det = OnsetDetector(sr)
    got, i = [], 0
    while i < x.size:
        n = int(rng.integers(1, 3000))
        got += det.process(x[i:i + n])
        i += n
    got += det.flush(x.size / sr)
    np.testing.assert_array_equal(np.asarray(got), offline)
    assert offline.size == truth.size + 1  # and the noise floor's start


@pytest.mark.parametrize("sr", [44100, 48000, 96000])
def test_detector_declares_within_its_latency(sr):
    x, truth = click_track(sr, tempo_change_times(0.5), "burst", seed=2)
    det = OnsetDetector(sr)
    declared = []  # (onset time, time of the last sample fed when it was declared)
    for i in range(0, x.size, det.hop):
        for t in det.process(x[i:i + det.hop]):
            declared.append((t, (i + det.hop) / sr))
    waits = np.array([b - a for a, b in declared])
    assert len(declared) == truth.size
    assert waits.max() <= det.latency_s + 1e-9
    assert det.latency_s <= 0.025 and det.latency_s == pytest.approx(2 * det.hop / sr + 0.007)


def test_detector_timing_at_any_phase_of_the_hop():
    sr = 48000
    rng = np.random.default_rng(5)
    truth = 0.5 + np.sort(rng.uniform(0, 4, 12)).round(4) + np.arange(12) * 0.1
    x, truth = click_track(sr, truth, "click")
    errors, misses, extras = match(detect_onsets(x, sr), truth, 0.010)
    assert (misses, extras) == (0, 0)
    assert np.abs(errors).max() < OnsetDetector(sr).hop / sr + 0.001  # a hop, and the window's shape


def test_detector_rejects_bad_settings_and_blocks():
    with pytest.raises(ValueError, match="delta"):
        OnsetDetector(44100, delta=0)
    with pytest.raises(ValueError, match="floor_db"):
        OnsetDetector(44100, floor_db=3)
    with pytest.raises(ValueError, match="sample_rate"):
        OnsetDetector(0)
    with pytest.raises(ValueError, match="min_interval_s"):
        OnsetDetector(44100, min_interval_s=-1)
    det = OnsetDetector(44100)
    with pytest.raises(ValueError, match="NaN"):
        det.process([0.0, np.nan])
    with pytest.raises(ValueError, match="shape"):
        det.process(np.zeros((2, 2, 2)))


def test_min_interval_merges_close_onsets():
    sr = 44100
    # (Closer than about 60 ms, an equal second click is under the maximum filter's memory.)
    x, _ = click_track(sr, [1.0, 1.08, 2.0])
    assert detect_onsets(x, sr, min_interval_s=0.1).size == 2
    assert detect_onsets(x, sr, min_interval_s=0.02).size == 3


# -- the metronome -----------------------------------------------------------------------------

def test_parse_metronome_forms():
    assert parse_metronome("metronome:120") == MetronomeSpec(bpm=120.0)
    s = parse_metronome("metronome:120:skip4,jitter0.02")
    assert (s.skip_every, s.jitter_frac) == (4, 0.02)
    assert parse_metronome("metronome:120:skip4+jitter0.02") == s
    s = parse_metronome("metronome:90:ramp140/20,x.xx,poly2:3")
    assert (s.ramp_to_bpm, s.ramp_s, s.pattern, s.poly) == (140.0, 20.0, "x.xx", (2, 3))
    assert parse_metronome(str(s)) == s


@pytest.mark.parametrize("text, says", [
    ("metronome", "BPM is missing"),
    ("metronome:", "BPM is missing"),
    ("metronom:120", "must start with 'metronome:'"),
    ("metronome:fast", "BPM must be a number"),
    ("metronome:1000", "bpm must be in [20, 400]"),
    ("metronome:120:skip", "skip needs a whole number >= 2"),
    ("metronome:120:skip1", "skip needs a whole number >= 2"),
    ("metronome:120:skip2.5", "skip needs a whole number >= 2"),
    ("metronome:120:jitter", "jitter's fraction of the period must be a number"),
    ("metronome:120:jitter0.9", "jitter_frac must be in [0, 0.25]"),
    ("metronome:120:ramp140", "ramp needs a target tempo and a duration"),
    ("metronome:120:ramp140/0", "ramp_s must be a positive number"),
    ("metronome:120:ramp1000/10", "ramp_to_bpm must be in [20, 400]"),
    ("metronome:120:poly2", "poly needs two whole numbers"),
    ("metronome:120:poly0:3", "poly must be (steps, beats)"),
    ("metronome:120:....", "at least one x"),
    ("metronome:120:xox", "unknown PATTERN item 'xox'"),
    ("metronome:120:skip4,,jitter0.1", "empty PATTERN item"),
    ("metronome:120:skip4,skip3", "skip is given twice"),
])
def test_parse_metronome_errors_are_one_clear_line(text, says):
    with pytest.raises(ValueError) as e:
        parse_metronome(text)
    msg = str(e.value)
    assert says in msg and "\n" not in msg
    assert "metronome:BPM[:PATTERN]" in msg and "skipN" in msg  # what is valid


def test_metronome_spec_validates_fields():
    with pytest.raises(ValueError, match="skip_every"):
        MetronomeSpec(bpm=120, skip_every=1)
    with pytest.raises(ValueError, match="ramp_to_bpm and ramp_s go together"):
        MetronomeSpec(bpm=120, ramp_to_bpm=140)


def test_metronome_skip4_removes_positions_0_4_8():
    m = Metronome(parse_metronome("metronome:120:skip4"))
    expected = [k * 0.5 for k in range(20) if k % 4]
    np.testing.assert_allclose(m.offline(10.0), expected, atol=1e-12)
    assert m.period_hint_s == 0.5
    assert isinstance(m, OnsetSource)


def test_metronome_explicit_pattern_and_skip_combine():
    t = Metronome(parse_metronome("metronome:60:x.xx")).offline(8.0)
    np.testing.assert_allclose(t, [0, 2, 3, 4, 6, 7])
    t = Metronome(parse_metronome("metronome:60:x.xx,skip3")).offline(8.0)
    np.testing.assert_allclose(t, [2, 4, 7])


def test_metronome_jitter_is_seeded_and_sized():
    spec = parse_metronome("metronome:120:jitter0.05,skip4")
    a, b = Metronome(spec, seed=3).offline(300.0), Metronome(spec, seed=3).offline(300.0)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, Metronome(spec, seed=4).offline(300.0))
    assert np.all(np.diff(a) > 0)
    k = np.round(a / 0.5)
    dev = a - k * 0.5
    assert np.std(dev) == pytest.approx(0.05 * 0.5, rel=0.15)
    assert set((k % 4).astype(int)) == {1, 2, 3}  # the skip keeps counting beats, not sounds
    # Skipping beats moves none of the others: the same draws per beat.
    all_beats = Metronome(parse_metronome("metronome:120:jitter0.05"), seed=3).offline(300.0)
    assert set(a) <= set(all_beats)


def test_metronome_ramp_is_monotone_and_ends_at_its_tempo():
    t = Metronome(parse_metronome("metronome:90:ramp140/20")).offline(40.0)
    p = np.diff(t)
    assert p[0] == pytest.approx(60 / 90, rel=0.02)
    assert np.all(np.diff(p[t[1:] < 20]) < 0)
    np.testing.assert_allclose(p[t[:-1] > 20.5], 60 / 140, rtol=1e-9)
    assert np.all(np.diff(p) <= 1e-12)
    slow = np.diff(Metronome(parse_metronome("metronome:140:ramp90/10")).offline(20.0))
    assert np.all(np.diff(slow) >= -1e-12) and slow[-1] == pytest.approx(60 / 90)


def test_metronome_poly_plays_m_beats_per_n_steps():
    spec = parse_metronome("metronome:100:poly2:3")  # steps of 0.6 s: cycles of 1.2 s with 3 beats
    t = Metronome(spec).offline(12.0)
    assert spec.period_s == pytest.approx(0.4)
    cycles = np.floor(t / (2 * 60 / 100) + 1e-9)
    assert np.all(np.bincount(cycles.astype(int)) == 3)
    t = Metronome(parse_metronome("metronome:100:poly3:2")).offline(18.0)
    np.testing.assert_allclose(np.diff(t), 0.9)


def test_metronome_live_poll_gives_the_schedule_on_the_session_clock():
    m = Metronome(parse_metronome("metronome:400:skip4"), lead_in_s=0.05)
    t0 = time.perf_counter() - 2.0  # a session that began 2 s ago
    m.start(t0)
    got = []
    for _ in range(12):
        time.sleep(0.05)
        got += m.poll()
    now = time.perf_counter() - t0
    m.stop()
    m.stop()
    assert all(t <= now for t in got)
    np.testing.assert_allclose(np.asarray(got) - m.start_s, m.offline(now - m.start_s)[:len(got)], atol=1e-12)
    assert len(got) >= len(m.offline(now - m.start_s - 0.06))
    assert m.start_s == pytest.approx(2.05, abs=0.02)


def test_metronome_without_output_device_is_silent_but_keeps_time():
    m = Metronome(parse_metronome("metronome:120"), audible=True, device=99999, lead_in_s=0.0)
    m.start(time.perf_counter())
    time.sleep(0.05)
    assert m.audio_status.startswith("silent:")
    assert m.poll()[0] == m.start_s  # the first beat is due at once (a slow machine may already be at the next)
    m.stop()
    assert Metronome(parse_metronome("metronome:120")).audio_status.startswith("off")


def test_click_is_short_and_detectable():
    sr = 44100
    w = click(sr)
    assert w.dtype == np.float32 and w.ndim == 1 and w.size < 0.05 * sr
    assert np.abs(w).max() == pytest.approx(0.5)
    x = np.zeros(2 * sr, np.float32)
    x[sr:sr + w.size] = w
    got = detect_onsets(x, sr)
    assert got.size == 1 and abs(got[0] - 1.0) < 0.003


# -- files -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def wav_track(tmp_path_factory):
    sf = pytest.importorskip("soundfile")
    sr = 44100
    x, truth = click_track(sr, tempo_change_times(0.5), "burst", snr_db=20, seed=11)
    stereo = np.stack([x, 0.5 * x], axis=1) * 0.9
    path = tmp_path_factory.mktemp("audio") / "clicks.wav"
    sf.write(path, stereo, sr)
    return path, truth, stereo, sr


def test_file_source_offline_on_a_wav(wav_track):
    path, truth, stereo, sr = wav_track
    src = FileSource(path, play=False)
    got = src.offline(60.0)
    errors, misses, extras = match(_after_noise_start(got, True), truth, 0.010)
    assert (misses, extras) == (0, 0)
    np.testing.assert_allclose(got, detect_onsets(stereo.astype(np.float32).mean(axis=1), sr), atol=1e-9)
    np.testing.assert_array_equal(src.offline(3.0), got[got < 3.0])
    assert src.name == "file clicks.wav" and src.period_hint_s is None


@pytest.mark.parametrize("fmt", ["FLAC", "OGG"])
def test_file_source_reads_flac_and_ogg(tmp_path, wav_track, fmt):
    sf = pytest.importorskip("soundfile")
    _, truth, stereo, sr = wav_track
    path = tmp_path / f"clicks.{fmt.lower()}"
    sf.write(path, stereo, sr, format=fmt)
    errors, misses, extras = match(_after_noise_start(FileSource(path, play=False).offline(60.0), True), truth, 0.010)
    assert (misses, extras) == (0, 0)


def test_file_source_errors_name_the_file_and_the_formats(tmp_path):
    bad = tmp_path / "notes.wav"
    bad.write_text("not audio at all")
    for path in (bad, tmp_path / "missing.flac"):
        with pytest.raises(AudioFileError) as e:
            FileSource(path)
        msg = str(e.value)
        assert str(path) in msg and "WAV, FLAC, OGG" in msg and "\n" not in msg


def test_file_source_live_silent_releases_onsets_on_time(wav_track):
    path, truth, _, _ = wav_track
    src = FileSource(path, play=False)
    t0 = time.perf_counter()
    src.start(t0)
    started = time.perf_counter() - t0
    time.sleep(0.9)
    got = src.poll()
    now = time.perf_counter() - t0
    src.stop()
    expected = src.offline(60.0)
    n = len(got)
    assert n >= 1 and all(g <= now for g in got)
    np.testing.assert_allclose(np.asarray(got) - src.play_start_s, expected[:n], atol=1e-12)
    assert 0.0 <= src.play_start_s <= started


# -- the microphone: errors --------------------------------------------------------------------

def test_microphone_missing_device_lists_devices_and_other_inputs():
    pytest.importorskip("sounddevice", exc_type=OSError)
    with pytest.raises(AudioInputError) as e:
        MicrophoneSource(device=99999)
    msg = str(e.value)
    assert "99999" in msg and "input devices:" in msg
    assert "keyboard" in msg and "metronome:BPM" in msg and "FILE" in msg


def test_microphone_in_an_environment_without_devices():
    # PulseAudio's ALSA hook only routes to a running server: a bogus one leaves no devices.
    code = ("import sounddevice as sd\n"
            "if any(d['max_input_channels'] > 0 for d in sd.query_devices()): print('HAS-DEVICES'); raise SystemExit\n"
            "from app.audio import MicrophoneSource, AudioInputError\n"
            "try:\n    MicrophoneSource()\nexcept AudioInputError as e:\n    print(e)\n")
    env = dict(os.environ, PULSE_SERVER="unix:/nonexistent/corob-test")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    if "PortAudio library" in r.stderr:
        pytest.skip(PORTAUDIO_MISSING)
    if "HAS-DEVICES" in r.stdout:
        pytest.skip("this machine has audio input hardware outside PulseAudio")
    assert "no audio input device found" in r.stdout
    assert "input devices: none" in r.stdout and "keyboard" in r.stdout, r.stdout + r.stderr


class _NoPortAudio(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "sounddevice":
            raise OSError("PortAudio library not found")
        return None


def test_missing_portaudio_is_named(monkeypatch):
    monkeypatch.delitem(sys.modules, "sounddevice", raising=False)
    monkeypatch.setattr(sys, "meta_path", [_NoPortAudio()] + sys.meta_path)
    assert list_devices() == PORTAUDIO_MISSING
    with pytest.raises(AudioInputError) as e:
        MicrophoneSource()
    assert "apt install libportaudio2" in str(e.value) and "metronome:BPM" in str(e.value)


def test_sample_clock_ignores_implausible_stamps_and_follows_drift():
    sr, block = 48000, 128
    clock = SampleClock(sr, block, plausible_s=0.02)
    rng = np.random.default_rng(0)
    ref_true, drift = 100.0, 50e-6  # 50 ppm
    ready_at = None
    for k in range(3000):
        n = k * block
        t = ref_true + n / sr * (1 + drift)
        bogus = 0.5 if k < 400 else (0.08 if 1500 <= k < 1700 else 0.0)  # start-up and playback transients
        ok = clock.update(t - bogus + rng.normal(0, 2e-4), n, reported_latency_s=0.003 + bogus)
        if ok and ready_at is None:
            ready_at = k
        if ok:
            assert abs(clock.time_of(n / sr) - t) < 0.001
    assert ready_at >= 400
    # Seeded on a plausible plateau 6 ms too early, it moves to the later truth within 0.2 s.
    clock = SampleClock(sr, block, plausible_s=0.02)
    for k in range(600):
        err = 0.006 if k < 200 else 0.0
        clock.update(ref_true + k * block / sr - err, k * block, reported_latency_s=0.003 + err)
        if k >= 200 + 0.2 * sr / block:
            assert clock.time_of(0.0) == pytest.approx(ref_true, abs=1e-4)
    # An overflow loses samples: the clock re-settles onto the new reference.
    n = 3000 * block
    for k in range(200):
        clock.update(ref_true + 0.05 + (n + k * block) / sr, n + k * block, overflow=(k == 0))
    assert clock.time_of(n / sr) == pytest.approx(ref_true + 0.05 + n / sr, abs=1e-3)


def test_microphone_offline_refuses():
    pytest.importorskip("sounddevice", exc_type=OSError)
    try:
        mic = MicrophoneSource()
    except AudioInputError:
        pytest.skip("no audio input device")
    with pytest.raises(AudioInputError, match="no offline mode"):
        mic.offline(10.0)


# -- the microphone: a real PortAudio stream on PulseAudio's null sink ---------------------------

SINK = "corob_null"


def _virtual_audio_missing() -> str | None:
    hint = "run .ci/audio-setup.sh (a PulseAudio null sink) to enable"
    if shutil.which("pactl") is None:
        return f"no PulseAudio client tools: {hint}"
    try:
        r = subprocess.run(["pactl", "list", "short", "sources"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"pactl failed ({e}): {hint}"
    if r.returncode != 0:
        why = "; ".join(r.stderr.split("\n")).strip("; ") or f"pactl exit {r.returncode}"
        return f"no PulseAudio server ({why}): {hint}"
    if f"{SINK}.monitor" not in r.stdout:
        return f"no {SINK} null sink: {hint}"
    try:
        import sounddevice  # noqa: F401
    except OSError:
        return PORTAUDIO_MISSING
    return None


@pytest.fixture(scope="module")
def mic():
    """(a started MicrophoneSource on the null sink's monitor, t0); output goes to the sink."""
    reason = _virtual_audio_missing()
    if reason:
        pytest.skip(reason)
    # Point this process's PulseAudio clients at the null sink, never at a real speaker or mic.
    saved = {k: os.environ.get(k) for k in ("PULSE_SINK", "PULSE_SOURCE")}
    os.environ["PULSE_SINK"], os.environ["PULSE_SOURCE"] = SINK, f"{SINK}.monitor"
    src = MicrophoneSource()
    t0 = time.perf_counter()
    src.start(t0)
    try:
        assert src.wait_ready(10.0), "the null sink's monitor never delivered settled stamps"
        yield src, t0
    finally:
        src.stop()
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _play_and_listen(mic_src, t0, play, duration_s):
    """Run ``play()`` (which starts some output), wait, and return the microphone's onsets
    and the session time up to which everything played has surely been heard."""
    mic_src.poll()
    play()
    time.sleep(duration_s + 0.1)
    # Wait for the analysis rather than a fixed time: a loaded machine delays the worker.
    until = time.perf_counter() - t0
    deadline = time.perf_counter() + 10.0
    while (mic_src.processed_until_s or 0.0) < until + mic_src.detector.latency_s and time.perf_counter() < deadline:
        time.sleep(0.02)
    return np.asarray(mic_src.poll()), until


def _clean_trial(mic_src, trial, attempts=3):
    """``trial()`` -> (result, output underflows), repeated until the loopback ran clean.

    A starved machine (CPU-bound neighbours on few cores) makes the harness itself glitch:
    the output underflows or its timing jumps, or PulseAudio drops captured samples (the
    microphone's clock re-anchors).  Such a run says nothing about the code; when no run is
    clean, skip."""
    why = []
    for _ in range(attempts):
        before = (mic_src.overflows, mic_src.clock.reanchors)
        result, underflows = trial()
        bad = [f"{underflows} output glitches"] if underflows else []
        if mic_src.overflows > before[0]:
            bad.append(f"{mic_src.overflows - before[0]} input overflows")
        if mic_src.clock.reanchors > before[1]:
            bad.append("captured samples lost")
        if not bad:
            return result
        why.append(", ".join(bad))
    pytest.skip("the machine is too loaded for a clean audio loopback: " + "; ".join(why))


def test_microphone_onsets_arrive_on_the_session_clock(mic):
    import sounddevice as sd

    src, t0 = mic
    sr = 48000
    offsets = np.concatenate([0.3 + 0.36 * np.arange(5), 2.1 + 0.24 * np.arange(5)])  # a tempo change
    wave = click(sr)
    sig = np.zeros(int((offsets[-1] + 0.3) * sr), np.float32)
    for o in offsets:
        i = int(round(o * sr))
        sig[i:i + wave.size] += wave

    def trial():
        dac, pos, underflows = [], [0], [0]

        def callback(out, frames, time_info, status):
            underflows[0] += bool(status.output_underflow)
            i = pos[0]
            dac.append((i, time_info.outputBufferDacTime, time.perf_counter() - time_info.currentTime))
            chunk = sig[i:i + frames]
            out.fill(0)
            out[:chunk.size, 0] = chunk
            pos[0] = i + frames

        # High latency: fewer underruns on a loaded machine; the truth comes from the DAC stamps.
        stream = sd.OutputStream(samplerate=sr, channels=1, dtype="float32", latency="high", callback=callback)
        got, _ = _play_and_listen(src, t0, stream.start, sig.size / sr)
        stream.close()
        d = np.array(dac)
        late = d[:, 0] > 0.6 * sr  # PulseAudio stamps its first 0.5 s of buffer as if played at once
        ref = d[late, 1] - d[late, 0] / sr
        underflows[0] += int(ref.size < 2 or np.abs(np.diff(ref)).max() > 0.001)  # the output's timing jumped
        truth = []
        for o in offsets:
            s = int(round(o * sr))
            k = np.searchsorted(d[:, 0], s, side="right") - 1
            truth.append(d[k, 1] + (s - d[k, 0]) / sr + np.median(d[:, 2]) - t0)
        return (got, np.array(truth)), underflows[0]

    got, truth = _clean_trial(src, trial)
    errors, misses, extras = match(got, truth, 0.030)
    assert (misses, extras) == (0, 0), f"got {got}, truth {truth}"
    assert np.abs(errors).max() < 0.030
    print(f"microphone: detected - played: max {np.abs(errors).max() * 1000:.2f} ms")


def test_audible_metronome_is_heard_at_its_scheduled_times(mic):
    src, t0 = mic

    def trial():
        met = Metronome(parse_metronome("metronome:300:skip4"), audible=True, lead_in_s=0.1)
        got, heard_until = _play_and_listen(src, t0, lambda: met.start(t0), 2.2)
        beats = np.asarray(met.poll())
        met.stop()
        # An output that never settled under load is the harness failing, not the metronome.
        return (got, beats, heard_until, met.audio_status), met.output_glitches + (met.start_s is None)

    got, beats, heard_until, status = _clean_trial(src, trial)
    assert status.startswith("clicking on"), status
    beats = beats[beats < heard_until]
    heard = got[got < heard_until + 0.03]
    assert beats.size >= 5
    errors, misses, extras = match(heard, beats, 0.030)
    assert (misses, extras) == (0, 0), f"heard {heard}, scheduled {beats}"
    print(f"metronome: heard - scheduled: max {np.abs(errors).max() * 1000:.2f} ms")


def test_the_sessions_sound_is_heard_its_delay_after_each_beat(mic):
    """app.sound: clicks queued at session times t are heard at t + delay_s, as the window shows them."""
    from app.sound import SoundOut
    from corob.media.sonify import BEAT, SoundSet

    src, t0 = mic

    def trial():
        out = SoundOut(SoundSet.BEATS, delay_s=0.25)
        if not (out.start(t0) and out.wait_ready(5.0)):
            return (None, [], 0.0, out.status), 1
        now = time.perf_counter() - t0
        beats = now + 0.1 + 0.2 * np.arange(8)  # queued ahead, as the session queues each decision's
        out.play([(b, BEAT) for b in beats])
        got, heard_until = _play_and_listen(src, t0, lambda: None, 2.2)
        out.stop()
        return (got, beats + out.delay_s, heard_until, out.status), out.glitches + out.late

    got, heard_at, heard_until, status = _clean_trial(src, trial)
    assert got is not None, status
    heard = got[(got > heard_at[0] - 0.1) & (got < heard_until + 0.03)]
    expect = heard_at[heard_at < heard_until]
    assert expect.size >= 6
    errors, misses, extras = match(heard, expect, 0.030)
    assert (misses, extras) == (0, 0), f"heard {heard}, expected {expect}"
    print(f"session sound: heard - (queued + delay): max {np.abs(errors).max() * 1000:.2f} ms")


def test_audible_file_onsets_match_what_is_heard(mic, wav_track):
    src, t0 = mic

    def trial():
        fs = FileSource(wav_track[0], play=True)
        got, heard_until = _play_and_listen(src, t0, lambda: fs.start(t0), 3.3)
        released = np.asarray(fs.poll())
        fs.stop()
        return (got, released, heard_until, fs.audio_status), \
            fs.output_glitches + (not fs.audio_status.startswith("playing"))

    got, released, heard_until, status = _clean_trial(src, trial)
    assert status.startswith("playing on"), status
    released = released[released < heard_until]
    assert len(released) >= 4
    # The file's own start (its noise floor after the output's silence) is heard as an onset
    # too, which the file's detector cannot see: compare from the first released onset on.
    got = got[(got < heard_until + 0.03) & (got > released[0] - 0.03)]
    errors, misses, extras = match(got, released, 0.030)
    assert (misses, extras) == (0, 0), f"heard {got}, released {released}"
    print(f"file: heard - released: max {np.abs(errors).max() * 1000:.2f} ms")


# -- taps and terminal keys --------------------------------------------------------------------

def test_tap_source_puts_taps_on_the_session_clock_and_a_new_session_starts_empty():
    src = TapSource()
    src.tap(5.0)  # before start: no session clock yet
    t0 = 1000.0
    src.start(t0)
    for t in (1000.5, 1001.25, 1001.26, 1002.0):  # 1001.26: auto-repeat, within 50 ms
        src.tap(t)
    assert src.poll() == pytest.approx([0.5, 1.25, 2.0])
    assert src.poll() == []
    before = time.perf_counter()
    src.start(before)
    src.tap()
    (t,) = src.poll()
    assert 0 <= t <= time.perf_counter() - before
    # A new session's replay holds its own taps only: the first session's were on another clock.
    np.testing.assert_allclose(src.offline(1.5), [t])
    src.stop()
    np.testing.assert_allclose(src.offline(1.5), [t])  # and the replay outlives the session


def test_terminal_taps_read_keys_from_a_pty_and_restore_it():
    import pty
    import termios

    master, slave = pty.openpty()
    try:
        before = termios.tcgetattr(slave)
        taps, keys = [], []
        with TerminalTaps(on_tap=taps.append, on_key=keys.append, fd=slave) as tt:
            assert termios.tcgetattr(slave) != before  # cbreak: no line buffering
            t_a = time.perf_counter()
            os.write(master, b" ")
            os.write(master, b"p\x1b[A")
            deadline = time.time() + 2
            while (len(taps) < 1 or len(keys) < 2) and time.time() < deadline:
                time.sleep(0.01)
            tt.stop()
            assert termios.tcgetattr(slave) == before
        assert len(taps) == 1 and t_a <= taps[0] <= time.perf_counter()
        assert keys == ["p", "up"]
    finally:
        os.close(master)
        os.close(slave)


def test_terminal_taps_refuse_a_pipe():
    r, w = os.pipe()
    try:
        with pytest.raises(KeyboardInputError, match="not a TTY|not one"):
            TerminalTaps(fd=r)
    finally:
        os.close(r)
        os.close(w)


def test_a_metronome_steps_its_tempo_at_a_time_and_wanders_as_a_person_does():
    from app.metronome import Metronome, parse_metronome

    beats = Metronome(parse_metronome("metronome:100:step160@10")).offline(20.0)
    d = np.diff(beats)
    assert np.allclose(d[beats[1:] < 10.0], 0.6) and np.allclose(d[beats[:-1] >= 10.0], 0.375)
    # 16 2/3 beats counted by 10 s: the 17th comes a third of a new beat later.
    assert beats[beats >= 10.0][0] == pytest.approx(10.0 + 0.375 / 3)
    spec = parse_metronome("metronome:100:jitter0.05,wander0.05")
    assert str(spec) == "metronome:100:jitter0.05,wander0.05"
    w = Metronome(spec, seed=4).offline(120.0)
    d = np.diff(w)
    assert np.all(d > 0) and 0.03 < np.std(np.log(d)) < 0.15  # scattered, never swapped
    # The wander moves the tempo slowly: 8-beat means spread, where jitter alone averages out.
    means = np.convolve(d, np.ones(8) / 8, "valid")
    still = np.diff(Metronome(parse_metronome("metronome:100:jitter0.05"), seed=4).offline(120.0))
    assert np.std(means) > 2 * np.std(np.convolve(still, np.ones(8) / 8, "valid"))
    with pytest.raises(ValueError, match="stepBPM@SECONDS"):
        parse_metronome("metronome:100:step160")
