"""A duet's film from its decoded frames and sound (``corob duet --video``, in a subprocess so that
MuJoCo loads the offscreen GL backend whatever the tests before it loaded): the MP4 has the frames
asked for, it moves, and its AAC track holds the knocks of both robots' voices."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
import wave

import numpy as np
import pytest

iio = pytest.importorskip("imageio.v3")
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

from corob.media import sonify  # noqa: E402


def _film(tmp_path, *args):
    """``corob duet --video ...`` as the README gives it, on a machine without a display and with no
    MUJOCO_GL chosen: the command picks the offscreen backend itself, before MuJoCo is imported."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    return subprocess.run([sys.executable, "-m", "app.cli", "duet", *args], env=env,
                          capture_output=True, text=True, timeout=600, cwd=tmp_path)


def test_a_short_film_has_its_frames_and_both_voices(tmp_path):
    out = tmp_path / "duet.mp4"
    p = _film(tmp_path, "--video", str(out), "--duration", "2", "--couple-at", "1", "--video-size", "160x96", "--json")
    if p.returncode == 2 and "renderer" in p.stderr and ctypes.util.find_library("EGL") is None:
        pytest.skip(f"no libEGL here (.ci/run installs libegl1): {p.stderr.strip().splitlines()[-1]}")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout.strip().splitlines()[-1])
    frames = np.stack(list(iio.imiter(out)))
    assert frames.shape == (50, 96, 160, 3)  # 2 s at 25 frames a second
    assert np.abs(np.diff(frames.astype(int), axis=0)).mean() > 0.1  # it moves
    wav = tmp_path / "sound.wav"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(out), "-vn", "-ac", "1",
                    "-ar", str(sonify.SAMPLE_RATE), str(wav)], check=True)
    with wave.open(str(wav)) as w:
        x = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float) / 32767
    assert x.size == pytest.approx(2.0 * sonify.SAMPLE_RATE, rel=0.05)
    assert summary["footsteps"] >= 10 and np.abs(x).max() > 0.1
    spec = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(x.size, 1 / sonify.SAMPLE_RATE)
    a = spec[(f > 185) & (f < 205)].mean()  # robot A's LH knock, 196 Hz
    b = spec[(f > 285) & (f < 305)].mean()  # robot B's LH knock, 1.5 x
    quiet = spec[(f > 3000) & (f < 4000)].mean()
    assert a > 5 * quiet and b > 5 * quiet


@pytest.mark.parametrize("args, words", [
    (["--video", "duet.gif"], "mp4"),
    (["--video", "duet.mp4", "--couple-at", "3", "--duration", "2"], "--couple-at"),
    (["--video", "duet.mp4", "--video-size", "10x10"], "--video-size"),
    (["--video", "duet.mp4", "--input", "metronome:120"], "--input"),
])
def test_the_film_refuses_bad_requests_before_simulating(tmp_path, args, words, capsys, monkeypatch):
    from app.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MUJOCO_GL", os.environ.get("MUJOCO_GL") or "egl")  # --video sets it; restored after
    try:
        rc = main(["duet", "--headless", *args])
    except SystemExit as e:  # argparse's own refusals
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, err
    assert words in err.strip().splitlines()[-1] and "Traceback" not in err
    assert not list(tmp_path.iterdir())
