"""What ``corob play --wav`` records: the clicks at the beats and each footstep at its touchdown.

The recording is read as a person's ears would split it: a high band for the clicks, and
each leg's own pitch for its footsteps; the touchdowns come from the run's .rrd (Rerun's
own reader), the beats from the metronome's schedule.
"""

from __future__ import annotations

import subprocess
import sys
import wave

import numpy as np
import pytest
from scipy import signal

from corob import presets
from corob.media.sonify import BEAT, footstep, mix

rr = pytest.importorskip("rerun")
pytest.importorskip("datafusion")


def _read_wav(path):
    with wave.open(str(path)) as w:
        sr = w.getframerate()
        x = np.frombuffer(w.readframes(w.getnframes()), "<i2") / 32767.0
    return x, sr


def click_times(x, sr, *, band=(1800.0, 4000.0), refractory_s=0.05):
    """Onsets of the high clicks: the band's envelope crossing a third of its peak."""
    sos = signal.butter(4, band, btype="bandpass", fs=sr, output="sos")
    env = np.abs(signal.sosfiltfilt(sos, x))
    thr = env.max() / 3
    above = np.flatnonzero((env[1:] >= thr) & (env[:-1] < thr)) + 1
    out, last = [], -np.inf
    for i in above:
        if (i - last) / sr > refractory_s:
            out.append(i / sr)
            last = i
    return np.array(out)


def _touchdowns(rrd):
    with rr.server.Server(host="127.0.0.1", datasets={"rec": [str(rrd)]}) as server:
        client = server.client()  # kept alive while the frame is read
        ds = client.get_dataset("rec")
        df = ds.reader(index="sim_time").to_pandas()
    col = "/footsteps:Scalars:scalars"
    s = df[["sim_time", col]].dropna()
    t, legs = [], []
    for ti, row in zip(s["sim_time"].dt.total_seconds().to_numpy(), s[col]):
        for g in np.flatnonzero(np.asarray(row, dtype=float) > 0.5):
            t.append(ti)
            legs.append(int(g))
    return np.array(t), np.array(legs)


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wav")
    wav, rrd = tmp / "out.wav", tmp / "out.rrd"
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--headless", "--duration", "20",
                        "--wav", str(wav), "--rrd", str(rrd)], capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"wrote {wav}" in p.stderr
    return wav, rrd


def test_the_wav_clicks_sit_at_the_metronomes_beats(recording):
    from app.metronome import Metronome, parse_metronome
    from app.play import DEFAULT_RATIO

    x, sr = _read_wav(recording[0])
    assert x.size == pytest.approx(20.1 * sr, abs=2)
    t0 = presets.load(presets.default_name()).t0_s
    beats = Metronome(parse_metronome(f"metronome:{60.0 / (DEFAULT_RATIO * t0):.2f}")).offline(20.0)
    heard = click_times(x, sr)
    assert len(heard) == len(beats) > 30
    assert np.abs(heard - beats).max() < 0.005


def test_the_wav_footsteps_sit_at_the_recorded_touchdowns_each_in_its_legs_pitch(recording):
    from app.metronome import Metronome, parse_metronome
    from app.play import DEFAULT_RATIO

    x, sr = _read_wav(recording[0])
    t, legs = _touchdowns(recording[1])
    assert len(t) > 100 and set(legs) == {0, 1, 2, 3}  # 20 s of walking, all four feet
    t0 = presets.load(presets.default_name()).t0_s
    beats = Metronome(parse_metronome(f"metronome:{60.0 / (DEFAULT_RATIO * t0):.2f}")).offline(20.0)
    expect = mix([(b, BEAT) for b in beats] + list(zip(t, legs)), x.size / sr, sample_rate=sr)
    # Nothing else sounds: the recording is exactly the beats and these footsteps.
    assert np.sqrt(np.mean((x - expect) ** 2)) < 0.01 * np.sqrt(np.mean(expect ** 2)) + 1e-4
    # Each footstep where its touchdown was: found by its own leg's pitch once every other sound
    # is taken out (a trot lands two feet within a few ms of each other).
    err = []
    for ti, g in zip(t, legs):
        w = footstep(sr, g)
        i0 = max(0, int((ti - 0.02) * sr))
        i1 = min(x.size, int((ti + 0.02) * sr) + w.size)
        own = np.zeros(i1 - i0)
        k = int(round(ti * sr)) - i0
        own[k:k + w.size] = w[:max(0, min(w.size, own.size - k))]
        alone = x[i0:i1] - expect[i0:i1] + own
        err.append((i0 + int(np.argmax(signal.correlate(alone, w, mode="valid")))) / sr - ti)
    assert np.abs(err).max() < 0.005


def test_a_bad_wav_path_is_refused_before_anything_runs(tmp_path):
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--headless", "--wav", str(tmp_path / "no" / "x.wav")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "does not exist" in p.stderr and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--headless", "--wav", str(tmp_path / "x.mp3")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "--wav must name a .wav file" in p.stderr
    assert not list(tmp_path.iterdir())
