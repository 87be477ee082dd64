"""``corob play`` headless: the .rrd it writes holds every entity, and the robot falls into step.

The recordings are read back with Rerun's own reader (a local catalog server on loopback).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corob import presets, units

rr = pytest.importorskip("rerun")
pytest.importorskip("datafusion")

from app.rerun_log import ENTITY_PATHS  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def _play(args, tmp_path, name="play.rrd"):
    out = tmp_path / name
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--headless", "--rrd", str(out), *args],
                       capture_output=True, text=True, timeout=600)
    return p, out


def _read(path):
    """Every column of a recording as a pandas frame indexed by sim_time, via Rerun's reader."""
    with rr.server.Server(host="127.0.0.1", datasets={"rec": [str(path)]}) as server:
        ds = server.client().get_dataset("rec")
        return ds.reader(index="sim_time").to_pandas()


def _series(df, entity, component="Scalars:scalars"):
    col = f"/{entity}:{component}"
    assert col in df.columns, f"{entity} missing from the recording"
    s = df[["sim_time", col]].dropna()
    t = s["sim_time"]
    t = t.dt.total_seconds().to_numpy() if hasattr(t, "dt") else t.to_numpy(dtype=float)
    rows = np.array([np.asarray(v, dtype=float) for v in s[col]])
    return t, rows[:, 0] if rows.ndim == 2 and rows.shape[1] == 1 else rows


@pytest.fixture(scope="module")
def metronome_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("metronome")
    p, out = _play(["--preset", "S5-4", "--input", "metronome:100:skip4", "--duration", "6"], tmp)
    assert p.returncode == 0, p.stderr
    return _read(out), p


def test_a_metronome_run_records_every_entity_with_the_right_lengths(metronome_run):
    df, _ = metronome_run
    frames = 60
    for entity, width in ENTITY_PATHS.items():
        t, v = _series(df, entity)
        assert (v.shape[1] if v.ndim == 2 else 1) == width, entity
        if entity.startswith(("neurons/cpg", "stimulus/")):
            assert len(v) == frames * units.STEPS_PER_DECISION, entity  # every CPG step
        elif entity.startswith("sync/"):
            assert len(v) == frames // 5, entity  # scores every 5 decisions
        else:
            assert len(v) == frames, entity
    for b in ("base", "LH_upper", "RF_lower"):
        assert f"/world/robot/{b}:Transform3D:translation" in df.columns
    # Impulses: 100 bpm with every 4th beat skipped, at whole CPG steps.
    t, imp = _series(df, "stimulus/impulse")
    beats = t[imp > 0.5]
    assert 6 * 100 / 60 * 0.75 - 2 <= len(beats) <= 6 * 100 / 60 * 0.75 + 1
    _, filt = _series(df, "stimulus/filtered")
    assert filt.max() > 0


def test_a_file_input_run_places_impulses_at_the_clicks(tmp_path):
    sf = pytest.importorskip("soundfile")
    sr = 44100
    clicks = np.arange(0.5, 5.0, 0.45)
    x = np.zeros(int(5.5 * sr))
    burst = np.random.default_rng(0).standard_normal(256) * np.exp(-np.arange(256) / 40)
    for c in clicks:
        i = int(c * sr)
        x[i:i + 256] += 0.5 * burst
    wav = tmp_path / "clicks.wav"
    sf.write(wav, x, sr)
    p, out = _play(["--preset", "S5-4", "--input", str(wav), "--duration", "5"], tmp_path)
    assert p.returncode == 0, p.stderr
    df = _read(out)
    t, imp = _series(df, "stimulus/impulse")
    got = t[imp > 0.5] - units.STEP_S  # the time column stamps the end of each step
    assert len(got) == len(clicks)
    assert np.max(np.abs(got - clicks)) <= 0.010 + units.STEP_S
    for entity in ENTITY_PATHS:
        _series(df, entity)


def test_bad_inputs_give_one_line_and_exit_code_2(tmp_path):
    bad = tmp_path / "notaudio.wav"
    bad.write_text("not audio at all")
    cases = [
        (["--preset", "nope"], "unknown preset 'nope'; available:"),
        (["--input", "metronome:fast"], "metronome"),
        (["--input", str(tmp_path / "missing.wav")], "no such file"),
        (["--input", str(bad)], "notaudio.wav"),
        (["--stim-window", "8-16"], "--stim-window"),
        (["--input", "mic"], "needs real time"),
        (["--input", "keyboard"], "needs real time"),
    ]
    for args, message in cases:
        p, _ = _play(args + ["--duration", "1"], tmp_path)
        assert p.returncode == 2, (args, p.stderr)
        err = p.stderr.strip().splitlines()
        assert message in p.stderr and "Traceback" not in p.stderr, (args, p.stderr)
        assert err[-1].startswith("corob play: error:"), err


def test_the_sync_score_rises_with_the_stimulus_and_falls_after_it(tmp_path):
    """The paper's Figure 6 shape for S3-4, its own entrainment example, at 1.25 x T0."""
    s34 = presets.load("S3-4")
    bpm = 60.0 / (1.25 * s34.t0_s)
    p, out = _play(["--preset", "S3-4", "--input", f"metronome:{bpm:.3f}", "--stim-window", "8:16",
                    "--duration", "26"], tmp_path)
    assert p.returncode == 0, p.stderr
    t, sync = _series(_read(out), "sync/wavelet")

    def mean(a, b):
        return sync[(t >= a) & (t < b)].mean()

    before, during, after = mean(5, 8), mean(13, 16.5), mean(23, 26)
    assert during > 1.3 * before
    assert during > 1.3 * after


def test_json_says_since_when_the_robot_has_been_locked_and_it_relocks_within_beats_of_a_tempo_step(tmp_path):
    p, _ = _play(["--duration", "14", "--input", "metronome:100:step160@8", "--json"], tmp_path)
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["lock_nm"] == "1:1" and out["beat_period_s"] == pytest.approx(0.375)
    # The first beat at 160 bpm is at 8.0 s; locked again within 4 of its beats, and held since.
    assert 8.0 <= out["locked_since_s"] <= 8.0 + 4 * 0.375
    assert out["scores"]["locked_since_s"] == out["locked_since_s"]


def test_json_reports_no_lock_for_a_robot_that_has_heard_nothing(tmp_path):
    p, _ = _play(["--duration", "4", "--input", "metronome:100", "--stim-window", "30:40", "--json"], tmp_path)
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["locked_since_s"] is None and out["onsets"] == 0 and out["lock_nm"] == ""


def _rubato_midi(path, bpm=110.0, beats=44, depth=0.08, phrase=8, noise=0.02, seed=3):
    """A performance MIDI, not quantised: quarter notes whose tempo swells and relaxes by 8 % over
    each 8-beat phrase, each note off its place by 2 % of a beat, as a player's are."""
    import mido

    rng = np.random.default_rng(seed)
    k = np.arange(beats)
    period = 60 / bpm * (1 + depth * np.sin(2 * np.pi * k / phrase))
    t = np.concatenate([[0.5], 0.5 + np.cumsum(period[:-1])]) + noise * 60 / bpm * rng.standard_normal(beats)
    mid = mido.MidiFile(ticks_per_beat=480)  # at the file's 120 bpm, 960 ticks a second: the times as played
    track = mido.MidiTrack()
    mid.tracks.append(track)
    events = sorted([(x, 90, 60 + i % 8) for i, x in enumerate(t)] + [(x + 0.15, 0, 60 + i % 8) for i, x in enumerate(t)])
    last = 0
    for x, velocity, note in events:
        tick = int(round(x * 960))
        track.append(mido.Message("note_on", note=note, velocity=velocity, time=tick - last))
        last = tick
    mid.save(str(path))
    return t


def test_a_played_midi_with_rubato_is_followed_through_its_ritardandos(tmp_path):
    pytest.importorskip("mido")
    t = _rubato_midi(tmp_path / "rubato.mid")
    p, _ = _play(["--duration", "22", "--input", str(tmp_path / "rubato.mid"), "--json"], tmp_path)
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["first_beat_s"] == pytest.approx(t[0], abs=0.01)
    assert out["locked_since_s"] is not None and out["lock_beats_from_first"] <= 8, out


def test_a_recording_whose_name_begins_with_mic_is_a_file_not_the_microphone(tmp_path):
    sf = pytest.importorskip("soundfile")
    sr = 44100
    x = np.zeros(3 * sr, dtype=np.float32)
    for t in np.arange(0.2, 2.9, 0.5):
        i = int(t * sr)
        x[i:i + 300] = 0.6 * np.exp(-np.arange(300) / 60.0)
    sf.write(tmp_path / "mic_take.wav", x, sr)
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--headless", "--duration", "2", "--input", "mic_take.wav",
                        "--events", "onsets", "--rrd", str(tmp_path / "m.rrd"), "--json"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout.strip().splitlines()[-1])["onsets"] >= 3
