"""A duet's film from its decoded frames and sound: the MP4 has the frames asked for, both robots'
landings flashed, and an AAC track whose knocks are the footsteps of both voices."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
iio = pytest.importorskip("imageio.v3")
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

from corob import duet, duet_video, presets, sonify  # noqa: E402
from corob.errors import UserError  # noqa: E402


def _egl_ok():
    try:
        from corob.body import Body, make_renderer

        r, _ = make_renderer(Body(), 32, 32)
        r.close()
        return True
    except Exception:
        return False


pytestmark = pytest.mark.skipif(not _egl_ok(), reason="no offscreen GL (MUJOCO_GL=egl or osmesa)")


def test_a_short_film_has_its_frames_and_both_voices(tmp_path):
    pair = [presets.load("cpg-normal-seeded-m1"), presets.load("cpg-normal-seeded-m3")]
    out, summary = duet_video.record_duet(pair, tmp_path / "duet.mp4", seconds=2.0, couple_at_s=1.0, fps=20,
                                          width=160, height=96)
    frames = np.stack(list(iio.imiter(out)))
    assert frames.shape[0] == 40 and frames.shape[1:] == (96, 160, 3)
    assert np.abs(np.diff(frames.astype(int), axis=0)).mean() > 0.1  # it moves
    wav = tmp_path / "sound.wav"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(out), "-vn", "-ac", "1",
                    "-ar", str(sonify.SAMPLE_RATE), str(wav)], check=True)
    import wave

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


def test_the_film_refuses_bad_requests_before_simulating(tmp_path):
    pair = [presets.load("cpg-normal-seeded-m1"), presets.load("cpg-normal-seeded-m3")]
    with pytest.raises(UserError, match="mp4"):
        duet_video.record_duet(pair, tmp_path / "duet.gif", seconds=2.0)
    with pytest.raises(UserError, match="couple_at_s"):
        duet_video.record_duet(pair, tmp_path / "duet.mp4", seconds=2.0, couple_at_s=3.0)
    with pytest.raises(UserError, match="two presets"):
        duet_video.record_duet(pair[:1], tmp_path / "duet.mp4", seconds=2.0)
    assert not list(tmp_path.iterdir())
    assert duet.LATENCY_S == 0.1
