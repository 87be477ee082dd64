"""What ``corob render`` puts in a video, decoded as a viewer would get it: the picture and its sound.

The MP4 is decoded with ffmpeg: its audio track must click at the beats and knock at the
footsteps (within one video frame), and its frames must show the beat lamp lit at the beats
and dark between them, with the strip of impulses, legs and sync under the 3D view.
"""

from __future__ import annotations

import os
import subprocess
import sys
import wave

import numpy as np
import pytest

from corob import presets, units

iio = pytest.importorskip("imageio.v3")
imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")

FPS = 20
W, H = 320, 240
STRIP = 80  # the strip's height at H = 240: a third, in whole macro blocks of 8


@pytest.fixture(scope="module")
def video(tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "fig6.mp4"
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    p = subprocess.run([sys.executable, "-m", "corob.cli", "render", "--preset", "S3-4", "--ratio", "0.8",
                        "--stim-on", "1", "--stim-off", "4", "--duration", "5", "--width", str(W), "--height", str(H),
                        "--fps", str(FPS), "--out", str(out)], env=env, capture_output=True, text=True, timeout=600)
    if p.returncode != 0 and "renderer" in p.stderr:
        pytest.skip(f"no offscreen GL here: {p.stderr.strip()}")
    assert p.returncode == 0, p.stderr
    return out


def _run_truth():
    """The same run, simulated here: beat times and footsteps (corob.sim.body.Footsteps), seconds."""
    from corob.model.stimulus import impulse_train, stimulus_period_steps
    from corob.sim.body import Body, Footsteps
    from corob.sim.evaluate import constant_schedule, natural_period_s, rollout

    p = presets.load("S3-4")
    body = Body(p.body)
    frames = 50
    t0 = natural_period_s(p.cpg, body, seed=111)
    stim = impulse_train(stimulus_period_steps(0.8, t0), frames * units.STEPS_PER_DECISION, skip_every=0)
    stim[:int(round(1 / units.STEP_S))] = 0
    stim[int(round(4 / units.STEP_S)):] = 0
    feet = Footsteps(body.timestep_s)
    steps, n = [], [0]

    def observe(b, j):
        if n[0] == 0:
            feet.reset(b.foot_contacts())
        _, leg = feet.update(b.foot_contacts()[None, :])
        steps.extend((n[0] * b.timestep_s, int(g)) for g in leg)
        n[0] += 1

    rollout(p.cpg, body, constant_schedule(0.5, 0.0, frames), seed=111, filter=p.filter, stimulus=stim,
            observer=observe, observe_every=1)
    beats = np.flatnonzero(stim > 0) * units.STEP_S
    return beats, steps


def _audio(path, tmp_path):
    wav = tmp_path / "track.wav"
    subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(path), "-vn", "-ac", "1",
                    "-ar", "48000", "-c:a", "pcm_s16le", str(wav)], check=True)
    with wave.open(str(wav)) as w:
        return np.frombuffer(w.readframes(w.getnframes()), "<i2") / 32767.0, w.getframerate()


def test_the_video_has_a_sound_track_with_clicks_at_the_beats_and_footsteps_at_the_touchdowns(video, tmp_path):
    from scipy import signal

    from test_app_sound import click_times

    x, sr = _audio(video, tmp_path)
    assert x.size / sr == pytest.approx(5.0, abs=0.2)
    beats, steps = _run_truth()
    heard = click_times(x, sr)
    assert len(heard) == len(beats) > 5
    assert np.abs(heard - beats).max() < 1.0 / FPS
    # footsteps: the low band (every knock is below 800 Hz, the clicks at 2.5 kHz), its onsets
    sos = signal.butter(4, 800.0, btype="lowpass", fs=sr, output="sos")
    env = np.abs(signal.sosfiltfilt(sos, x))
    thr = 0.15 * env.max()
    onsets = np.flatnonzero((env[1:] >= thr) & (env[:-1] < thr)) / sr
    t_steps = np.array([t for t, _ in steps])
    assert len(t_steps) > 10
    # every footstep is heard within a frame, and every low sound heard is a footstep
    assert all(np.abs(onsets - t).min() < 1.0 / FPS for t in t_steps)
    assert all(np.abs(t_steps - o).min() < 1.0 / FPS for o in onsets)


def test_the_video_shows_the_beat_lamp_at_the_beats_and_the_strip_under_the_view(video):
    frames = iio.imread(video)
    assert frames.shape[1:] == (H + STRIP, W, 3)
    beats, _ = _run_truth()
    sky = frames[:, :H // 2].astype(int)  # the lamp floats above the robot; the feet's flashes are below
    r, g, b = sky[..., 0], sky[..., 1], sky[..., 2]
    lamp = ((r > 220) & (g > 200) & (b < 120)).sum(axis=(1, 2)) > 30
    t = np.arange(len(frames)) / FPS
    lit = np.array([np.any((beats <= ti + 1e-9) & (beats > ti - 0.12)) for ti in t])
    assert lit.sum() > 5
    assert (lamp == lit).mean() > 0.9, f"lamp matches the beats in {(lamp == lit).mean():.0%} of frames"
    strip = frames[:, H:].astype(int)
    # the impulses' ticks (2 px wide, a third of the strip high): none before the beats start, then always some
    ticks = ((strip[..., 0] > 225) & (strip[..., 1] > 215) & (strip[..., 2] < 110)).sum(axis=(1, 2))
    assert ticks[t < 0.9].max() < 10 and ticks[(t > 2.0) & (t < 4.0)].min() > 20
    assert (strip.max(axis=2) > 150).sum(axis=(1, 2)).min() > 100  # labels and lines are drawn
