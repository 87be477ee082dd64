"""``corob duet`` headless: the --json last line, the .rrd's entities read back with Rerun's reader,
the footsteps in the --wav in each robot's voice, and one-line errors for bad options."""

from __future__ import annotations

import json
import subprocess
import sys
import wave

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
pytest.importorskip("datafusion")


def _duet(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "app.cli", "duet", "--headless", *args],
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("duet")
    rrd, wav = tmp / "duet.rrd", tmp / "duet.wav"
    p = _duet("--duration", "6", "--json", "--rrd", str(rrd), "--wav", str(wav), "--delay-ms", "20")
    assert p.returncode == 0, p.stderr
    return p, rrd, wav


def test_json_is_the_last_line_with_the_measures(short_run):
    p, _, _ = short_run
    out = json.loads(p.stdout.strip().splitlines()[-1])
    for key in ("nm", "nm_index", "plv", "periods_s", "robots", "latency_ms"):
        assert key in out
    assert set(out["periods_s"]) == {"A", "B"}
    for x in "AB":
        assert out["periods_s"][x]["coupled"] > 0 and out["periods_s"][x]["uncoupled"] > 0
    assert out["periods_s"]["A"]["uncoupled"] == pytest.approx(0.233, abs=0.02)
    assert out["latency_ms"] == pytest.approx(120.0)
    assert 0.0 <= out["nm_index"] <= 1.0 and [r["adaptive"] for r in out["robots"]] == [True, False]


def test_the_recording_holds_both_robots_and_the_measures(short_run):
    _, rrd, _ = short_run
    with rr.server.Server(host="127.0.0.1", datasets={"rec": [str(rrd)]}) as server:
        ds = server.client().get_dataset("rec")
        df = ds.reader(index="sim_time").to_pandas()
    cols = set(df.columns)
    for x in "AB":
        for entity in ("neurons/cpg", "stimulus/impulse", "footsteps"):
            assert f"/robots/{x}/{entity}:Scalars:scalars" in cols, (x, entity)
    for entity in ("duet/nm_index", "duet/plv", "duet/period_s", "status/compute_ms"):
        assert f"/{entity}:Scalars:scalars" in cols, entity
    assert any(c.startswith("/world/robot/r1/base") for c in cols)
    heard = df[["/robots/A/stimulus/impulse:Scalars:scalars"]].dropna()
    values = np.array([np.asarray(v, dtype=float)[0] for v in heard.iloc[:, 0]])
    assert values.size == 720 and set(np.unique(values)) <= {0.0, 0.5} and (values > 0).sum() >= 10


def test_the_wav_has_both_voices(short_run):
    _, _, wav = short_run
    with wave.open(str(wav)) as w:
        rate = w.getframerate()
        x = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float) / 32767
    assert x.size == pytest.approx(6.1 * rate, rel=0.01)
    spec = np.abs(np.fft.rfft(x))
    f = np.fft.rfftfreq(x.size, 1 / rate)

    def energy(lo, hi):
        return spec[(f >= lo) & (f < hi)].sum()

    # Voice 0's LH knock is 196 Hz, voice 1's (robot B) 1.5 x: 294 Hz; both feet sound.
    assert energy(180, 210) > 0.05 * spec.sum() / 10 and energy(280, 310) > 0.05 * spec.sum() / 10


@pytest.mark.parametrize("args, words", [
    (["--deaf", "Z"], "--deaf 'Z': name robots by letter, A, B"),
    (["--coupling", "-1"], "--coupling"),
    (["--robots", "1"], "--robots"),
    (["--preset", "no-such-preset"], "no-such-preset"),
    (["--input", "keyboard"], "needs real time"),
    (["--adaptive", "Q"], "--adaptive 'Q'"),
])
def test_bad_options_are_one_line_errors(args, words, tmp_path, capsys):
    from app.cli import main

    try:
        rc = main(["duet", "--headless", "--duration", "1", "--rrd", str(tmp_path / "x.rrd"), *args])
    except SystemExit as e:  # argparse's own refusals
        rc = e.code
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert words in lines[-1] and len(lines) <= 3
    assert "Traceback" not in err and not (tmp_path / "x.rrd").exists()


@pytest.mark.skipif(__import__("shutil").which("Xvfb") is None, reason="needs Xvfb (apt install xvfb)")
def test_the_window_shows_both_robots_moving_with_the_duet_numbers(tmp_path):
    """``corob duet`` in a real window under Xvfb: two robots (two separate clusters of orange legs) in
    the 3D view, moving, and the live numbers drawn; the run ends cleanly on Ctrl-C."""
    import os
    import signal
    import time

    mss = pytest.importorskip("mss")
    from scipy import ndimage

    from xvfb import start_xvfb

    xvfb, disp = start_xvfb(1280, 800)
    if xvfb is None:
        pytest.skip("Xvfb did not start")
    env = {**os.environ, "DISPLAY": disp, "MUJOCO_GL": "glfw"}
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "duet", "--sound", "off"], env=env, cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    shots = []
    try:
        with mss.MSS(display=disp) as sct:
            def grab():
                img = sct.grab(sct.monitors[0])
                return np.frombuffer(img.rgb, np.uint8).reshape(img.size[1], img.size[0], 3).astype(np.int16)

            deadline = time.time() + 60
            while time.time() < deadline:
                img = grab()
                if (img.max(axis=2) > 12).mean() > 0.1 and (img[:150, :150].min(axis=2) > 200).sum() > 80:
                    break
                assert proc.poll() is None, proc.communicate()[1]
                time.sleep(0.2)
            else:
                pytest.fail("the window never showed its overlay")
            for _ in range(6):
                time.sleep(1.0)
                shots.append(grab())
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
        xvfb.terminate()
        xvfb.wait(5)
    assert proc.returncode == 0, err
    assert "2 robots" in err
    ys, xs = np.nonzero(shots[0].max(axis=2) > 12)
    x0, y0, x1, y1 = xs.min(), ys.min(), xs.max() + 1, ys.max() + 1
    w, h = x1 - x0, y1 - y0
    for i, img in enumerate(shots):
        view = img[y0:y0 + int(0.8 * h), x0:x0 + int(0.7 * w)].copy()
        view[:int(0.3 * h), :int(0.2 * w)] = 0  # the live numbers
        r, g, b = view[..., 0], view[..., 1], view[..., 2]
        legs = ndimage.binary_dilation((r > 170) & (g > 80) & (g < 170) & (b < 90), iterations=6)
        labels, k = ndimage.label(legs)
        sizes = np.bincount(labels.ravel())[1:]
        assert (sizes > 300).sum() >= 2, f"screenshot {i}: {(sizes > 300).sum()} robots in view (clusters {sorted(sizes)[-4:]})"
        assert (img[y0:y0 + 140, x0:x0 + 140].min(axis=2) > 200).sum() > 80, f"screenshot {i}: no live numbers"
    moved = [(np.abs(a - b).max(axis=2) > 8).mean() > 0.002 for a, b in zip(shots, shots[1:])]
    # A software GL window on a loaded 2-core machine can miss a second now and then; a frozen one misses all.
    assert sum(moved) >= len(moved) // 2, f"the window stood still ({sum(moved)} of {len(moved)} pairs differ)"
