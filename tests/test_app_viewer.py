"""The MuJoCo window under Xvfb: space-bar taps reach the robot as impulses at their own CPG steps."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (apt install xvfb)")


@pytest.fixture(scope="module")
def display():
    from xvfb import start_xvfb

    proc, disp = start_xvfb(1024, 768)
    if proc is None:
        pytest.skip("Xvfb did not start")
    yield disp
    proc.terminate()
    proc.wait(5)


SCRIPT = textwrap.dedent("""
    import json, math, threading, time
    import numpy as np
    from corob import presets, units
    from corob.sim.body import Body
    from corob.sim.robot import Robot
    from app.keyboard import TapSource
    from app.session import Session
    from app.viewer import Viewer

    p = presets.load("S5-4")
    body = Body(p.body)
    taps = TapSource()
    viewer = Viewer(body, on_tap=taps.tap, title_lines=["test"], x_keys=False)  # the callback's path

    class Impulses:
        def __init__(self): self.steps = []
        def frame(self, rec, scores, body):
            self.steps += [rec.frame * units.STEPS_PER_DECISION + k for k in np.flatnonzero(rec.stim)]
        def event(self, text, level="INFO"): pass

    sink = Impulses()
    s = Session(Robot(p.cpg, body, p.filter), taps, sinks=[sink, viewer], realtime=True, duration_s=7.0,
                lock=viewer.lock, resync_s=30.0)  # no re-anchoring: a loaded machine only lags
    sent = []
    def press():
        time.sleep(1.5)              # past the window's start-up, when the clock may re-anchor once
        for k in range(8):
            time.sleep(0.23)
            t = time.perf_counter()
            sent.append((t, s.to_session_time(t)))
            viewer._key(32)          # the space bar, through the viewer's key callback
    threading.Thread(target=press, daemon=True).start()
    s.run()
    viewer.close()
    expect = [int(math.floor(ts / units.STEP_S + 1e-9)) for _, ts in sent]
    print(json.dumps({"steps": [int(x) for x in sink.steps], "expect": expect, "late": s.queue.late}))
""")


def test_space_bar_taps_arrive_as_impulses_at_their_steps(display):
    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}
    p = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    import json

    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["late"] == 0
    assert out["steps"] == out["expect"]


def test_corob_play_runs_in_a_window(display, tmp_path):
    """The window path end to end: the viewer opens, the session runs paced, the .rrd is written."""
    rrd = tmp_path / "window.rrd"
    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}
    p = subprocess.run([sys.executable, "-m", "app.cli", "play", "--preset", "S5-4", "--duration", "2",
                        "--rrd", str(rrd)], env=env, capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    assert "2.0 s simulated" in p.stderr and rrd.stat().st_size > 10_000


def _play_with_space_bar(display, tmp_path, gaps, *extra):
    """``corob play --input keyboard`` in a window under Xvfb, the space bar pressed for real (XTest) with
    ``gaps`` (s) after each press; returns the run's ``--json`` object."""
    import json
    import time

    env = {**os.environ, "DISPLAY": display, "MUJOCO_GL": "glfw"}
    play = subprocess.Popen([sys.executable, "-m", "app.cli", "play", "--input", "keyboard", "--duration", "16",
                             "--rrd", str(tmp_path / "taps.rrd"), "--sound", "off", "--json", *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        wid = ""
        for _ in range(240):  # until the window is mapped (a first run compiles the kernels)
            r = subprocess.run(["xdotool", "search", "--onlyvisible", "--name", "corob"], env=env,
                               capture_output=True, text=True)
            wid = r.stdout.split()[0] if r.stdout.split() else ""
            if wid or play.poll() is not None:
                break
            time.sleep(0.25)
        assert wid, play.communicate()[1]
        time.sleep(1.5)
        geo = dict(line.split("=") for line in subprocess.run(
            ["xdotool", "getwindowgeometry", "--shell", wid], env=env, capture_output=True, text=True).stdout.split())
        subprocess.run(["xdotool", "mousemove", str(int(geo["X"]) + 200), str(int(geo["Y"]) + 200)], env=env, check=True)
        cmd = ["xdotool"]
        for g in gaps:  # one process: its sleeps keep the person's timing, not a process start's
            cmd += ["key", "space", "sleep", f"{g:.3f}"]
        subprocess.run(cmd, env=env, check=True, timeout=30)
        out, err = play.communicate(timeout=120)
    finally:
        if play.poll() is None:
            play.kill()
    assert play.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])


needs_xdotool = pytest.mark.skipif(shutil.which("xdotool") is None, reason="needs xdotool (apt install xdotool)")


@needs_xdotool
def test_a_persons_space_bar_taps_in_the_window_lock_the_default_within_six_beats(display, tmp_path):
    """Real key presses (XTest, as a keyboard makes them) at 115 bpm with a person's 3 % scatter:
    the taps keep their timing however slowly the window draws, and the robot locks."""
    import numpy as np

    res = _play_with_space_bar(display, tmp_path, 60 / 115 * (1 + 0.03 * np.random.default_rng(5).standard_normal(14)))
    assert res["onsets"] == 14, res
    assert res["beat_period_s"] == pytest.approx(60 / 115, rel=0.05)  # the taps' own tempo arrived
    assert res["lock_nm"] and res["lock_beats_from_first"] <= 6, res


@needs_xdotool
def test_space_bar_taps_reach_the_robot_inside_a_stimulus_window(display, tmp_path):
    res = _play_with_space_bar(display, tmp_path, [0.5] * 6, "--stim-window", "0:60")
    assert res["onsets"] == 6, res
