"""What a person sees in ``corob play``'s window, read from screenshots of the real window under Xvfb.

Pixels, not code paths: a frozen robot, a camera that loses the robot, a missing overlay or
a dark beat lamp all fail here (the frozen window once passed every other test).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

pytestmark = pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (apt install xvfb)")
mss = pytest.importorskip("mss")

W, H = 1280, 800


@pytest.fixture(scope="module")
def display():
    from xvfb import start_xvfb

    proc, disp = start_xvfb(W, H)
    if proc is None:
        pytest.skip("Xvfb did not start")
    yield disp
    proc.terminate()
    proc.wait(5)


def _grab(sct) -> np.ndarray:
    img = sct.grab(sct.monitors[0])
    return np.frombuffer(img.rgb, np.uint8).reshape(img.size[1], img.size[0], 3).astype(np.int16)


def _window_box(img):
    """The window's bounding box on the black root window: (x0, y0, x1, y1)."""
    ys, xs = np.nonzero(img.max(axis=2) > 12)
    return xs.min(), ys.min(), xs.max() + 1, ys.max() + 1


def _scene(img, box):
    """The 3D view: the window less the figure column on the right and the text boxes on the left."""
    x0, y0, x1, y1 = box
    w, h = x1 - x0, y1 - y0
    view = img[y0:y1, x0:x0 + int(0.68 * w)].copy()
    view[: int(0.4 * h), : int(0.2 * w)] = 0  # the live numbers
    view[int(0.84 * h):, :] = 0  # title and keys
    return view


def _orange(view):
    """The robot's legs (orange capsules)."""
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    return (r > 170) & (g > 80) & (g < 170) & (b < 90)


def _lamp(view):
    r, g, b = view[..., 0], view[..., 1], view[..., 2]
    return (r > 235) & (g > 225) & (b < 110)


def test_corob_play_shows_a_moving_robot_in_view_with_its_overlay_and_a_beat_lamp(display, tmp_path):
    """``corob play`` with no arguments, 14 s in the window: it moves, stays in view, is labelled, and shows the beat."""
    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "play"], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    shots = []
    try:
        with mss.MSS(display=display) as sct:
            deadline = time.time() + 120  # a first run compiles the CPG kernel (tens of seconds)
            while time.time() < deadline:  # until the session runs: its eight lines of live numbers are drawn
                img = _grab(sct)
                if (img.max(axis=2) > 12).mean() > 0.1:
                    x0, y0, _, _ = _window_box(img)
                    if (img[y0 + 140:y0 + 190, x0 + 5:x0 + 150].min(axis=2) > 190).sum() > 100:
                        break
                assert proc.poll() is None, proc.communicate()[1]
                time.sleep(0.3)
            else:
                pytest.fail("the window never showed the session's live numbers")
            t_first = time.perf_counter()
            for k in range(21):  # 14 s, 0.7 s apart
                time.sleep(max(0.0, t_first + 0.7 * k - time.perf_counter()))
                shots.append(_grab(sct))
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "s simulated" in err
    import imageio.v3 as iio

    for i in (0, len(shots) - 1):  # kept for a person to look at when this fails
        iio.imwrite(tmp_path / f"window-{i}.png", shots[i].astype(np.uint8))
    box = _window_box(shots[0])
    x0, y0, x1, y1 = box
    area = (x1 - x0) * (y1 - y0)
    moved = [(np.abs(a[y0:y1, x0:x1] - b[y0:y1, x0:x1]).max(axis=2) > 8).sum() / area > 0.005
             for a, b in zip(shots, shots[1:])]
    # A software GL renderer on a loaded 2-core machine can miss a 0.7 s interval now and then;
    # a frozen window misses them all.
    assert sum(moved) >= 0.9 * len(moved), f"only {sum(moved)} of {len(moved)} screenshot pairs 0.7 s apart differ"
    assert not any(a == b is False for a, b in zip(moved, moved[1:])), "the window stood still for 1.4 s"
    lit = []
    for i, img in enumerate(shots):
        view = _scene(img, box)
        legs = _orange(view)
        assert legs.sum() > 150, f"screenshot {i}: the robot is not in view"
        ys, xs = np.nonzero(legs)
        vh, vw = legs.shape
        assert 0.15 * vw < xs.mean() < 0.85 * vw and 0.15 * vh < ys.mean() < 0.85 * vh, \
            f"screenshot {i}: the robot drifts to the edge of the view ({xs.mean():.0f}, {ys.mean():.0f} of {vw}x{vh})"
        numbers = img[y0:y0 + 190, x0:x0 + 160]
        assert (numbers.min(axis=2) > 200).sum() > 150, f"screenshot {i}: the live numbers are not drawn"
        keys = img[y1 - 80:y1, x0:x0 + 600]
        assert (keys.min(axis=2) > 200).sum() > 300, f"screenshot {i}: the key help is not drawn"
        figures = img[y0:y1, x0 + int(0.72 * (x1 - x0)):x1]
        assert (figures.min(axis=2) > 200).sum() > 100, f"screenshot {i}: the figures are not drawn"
        lit.append(_lamp(view).sum() > 30)
    # 0.29 s beats, lit 0.12 s each: a fair share of random instants shows the lamp on, and not all.
    assert 2 <= sum(lit) <= len(lit) - 2, f"the beat lamp was lit in {sum(lit)} of {len(lit)} screenshots"


WINDOW_SCRIPT = textwrap.dedent("""
    import json
    from corob import presets, units
    from corob.sim.body import Body
    from corob.sim.robot import Robot
    from app.metronome import Metronome, parse_metronome
    from app.session import Session
    from app.viewer import BEAT_LIT_S, Viewer

    p = presets.load(presets.default_name())
    body = Body(p.body)
    viewer = Viewer(body, title_lines=["test"])
    src = Metronome(parse_metronome("metronome:150"))
    beats = []

    class Beats:
        def frame(self, rec, scores, body): beats.extend(rec.onsets)
        def event(self, text, level="INFO"): pass

    s = Session(Robot(p.cpg, body, p.filter), src, sinks=[Beats(), viewer], realtime=True, duration_s=5.0,
                resync_s=30.0)
    s.run()
    viewer.close()
    print(json.dumps({"beats": beats, "lamp": viewer.lamp_log, "lit_s": BEAT_LIT_S,
                      "delay": s.display_delay_s, "hz": viewer.display_hz, "overlays": viewer.overlays}))
""")


def test_the_beat_lamp_is_lit_at_every_beat_and_dark_between(display):
    """The window's own pictures: lit within BEAT_LIT_S after each beat, dark otherwise, at the display rate."""
    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}
    p = subprocess.run([sys.executable, "-c", WINDOW_SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    beats = np.array(out["beats"])
    lamp = np.array(out["lamp"], dtype=float)
    assert len(beats) >= 10 and np.allclose(np.diff(beats), 0.4, atol=1e-9)
    shown, on = lamp[:, 0], lamp[:, 1] > 0.5
    since = np.array([min([t - b for b in beats if b <= t] or [np.inf]) for t in shown])
    expect = since <= out["lit_s"]
    assert (on == expect).mean() > 0.99
    # the beats the window reached were seen lit, each in at least one picture (a loaded machine may
    # stall the 60 Hz display thread past a 0.12 s flash now and then)
    reached = beats[beats < shown.max() - 0.2]
    seen = [on[(shown >= b) & (shown <= b + out["lit_s"])].any() for b in reached]
    assert sum(seen) >= 0.9 * len(reached), f"only {sum(seen)} of {len(reached)} beats lit the lamp"
    assert 0.2 < on.mean() < 0.45  # 0.12 s of each 0.4 s
    assert out["hz"] > 30 and out["overlays"] > 5
