"""The real-time app's budget: compute per 0.1 s frame, onset-detector latency, tap-to-impulse latency.

    .venv/bin/python benchmarks/realtime.py [--seconds 20] [--preset NAME] [--no-window]

* compute per frame: a real-time session (wall-clock paced, as in the window, without the
  window) with the built-in metronome and Rerun logging to a file; the median and 99th
  percentile of the time from a decision's start to its end (robot, impulses, scores),
  against a 5 ms target (20x real time);
* the onset detector's algorithmic latency (what it must wait for before it can declare an
  onset) at its default settings;
* tap-to-impulse inside the process: a tap stamped at the key event, until the decision that
  places it at its CPG step starts computing (bounded below by the one-decision lag that
  lets every onset land on its own step, see ``app.session``);
* the window with its figures and the sound on (``corob play`` as a person gets it; under
  Xvfb when there is no display): compute per frame, the pictures the window syncs per
  second and its overlay (texts and figures) updates per second, and the sound's timing:
  from a footstep's touchdown to the speaker (by design the window's delay), and from the
  moment the session knows a footstep to the output callback that mixes it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import threading
import time

import numpy as np

from corob import presets, units
from corob.sim.body import Body
from corob.sim.robot import Robot

from app.keyboard import TapSource
from app.metronome import Metronome, parse_metronome
from app.onsets import OnsetDetector
from app.rerun_log import RerunLogger
from app.session import Session


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--preset", default=None)
    ap.add_argument("--no-window", action="store_true", help="skip the window and sound part")
    args = ap.parse_args()
    p = presets.load(args.preset or presets.default_name())
    body = Body(p.body)

    # 1. Compute per frame in a paced session with logging.
    bpm = 60.0 / (1.25 * p.t0_s)
    src = Metronome(parse_metronome(f"metronome:{bpm:.2f}"), seed=0, audible=False)
    with tempfile.TemporaryDirectory() as tmp:
        log = RerunLogger(body, rrd=os.path.join(tmp, "bench.rrd"))
        s = Session(Robot(p.cpg, body, p.filter), src, sinks=[log], realtime=True, duration_s=args.seconds)
        s.run()
        log.close()
    ct = np.array(s.compute_times) * 1000
    ft = np.array(s.frame_times) * 1000
    print(f"corob real-time budget ({p.name}, {args.seconds:.0f} s paced session, Rerun to file)")
    print(f"  compute per 0.1 s frame: median {np.median(ct):.2f} ms, 99th percentile {np.percentile(ct, 99):.2f} ms,"
          f" max {ct.max():.2f} ms (target: 99th < 5 ms)")
    print(f"  with Rerun logging:      median {np.median(ft):.2f} ms, 99th percentile {np.percentile(ft, 99):.2f} ms,"
          f" max {ft.max():.2f} ms")

    # 2. Detector latency.
    det = OnsetDetector(48000)
    print(f"  onset detector algorithmic latency: {det.latency_s * 1000:.1f} ms at 48 kHz (defaults)")

    # 3. Tap to impulse: taps on a thread at random times, measured until their decision starts.
    taps = TapSource()
    s = Session(Robot(p.cpg, body, p.filter), taps, realtime=True, duration_s=6.0)
    starts = {}
    orig = s._decision

    def timed(t_frame, behind, hint):
        starts[s.frame] = time.perf_counter()
        return orig(t_frame, behind, hint)

    s._decision = timed
    stamps = []

    def tapper():
        rng = np.random.default_rng(1)
        time.sleep(0.5)
        for _ in range(20):
            time.sleep(float(rng.uniform(0.15, 0.3)))
            t = time.perf_counter()
            stamps.append(t)
            taps.tap(t)

    th = threading.Thread(target=tapper)
    th.start()
    s.run()
    th.join()
    t0 = s._t0
    lat = []
    for t in stamps:
        frame = int((t - t0) / units.DECISION_S)
        if frame in starts:
            lat.append((starts[frame] - t) * 1000)
    lat = np.array(lat)
    print(f"  tap to impulse (in process): median {np.median(lat):.1f} ms, max {lat.max():.1f} ms over {lat.size} taps"
          f" (the impulse lands on the tap's own CPG step; late taps: {s.queue.late})")
    if not args.no_window:
        window_and_sound(p, args.seconds)


def window_and_sound(p, seconds: float) -> None:
    """4. ``corob play``'s window (figures on) and sound, paced, with the metronome."""
    import shutil
    import subprocess

    xvfb = None
    if not os.environ.get("DISPLAY"):
        if shutil.which("Xvfb") is None:
            print("  window: skipped (no display and no Xvfb)")
            return
        xvfb = subprocess.Popen(["Xvfb", ":77", "-screen", "0", "1280x800x24", "-nolisten", "tcp"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.environ["DISPLAY"] = ":77"
        import atexit

        atexit.register(xvfb.terminate)  # after GLFW's own exit handler (registered later, run first)
        time.sleep(1.0)
    os.environ["MUJOCO_GL"] = "glfw"
    from corob.media.sonify import SoundSet

    from app.sound import SoundOut
    from app.viewer import Viewer

    body = Body(p.body)
    viewer = Viewer(body, title_lines=[f"benchmark: {p.name}"])
    try:
        speaker = SoundOut(SoundSet.BOTH)
        bpm = 60.0 / (1.25 * p.t0_s)
        src = Metronome(parse_metronome(f"metronome:{bpm:.2f}"), seed=0)
        s = Session(Robot(p.cpg, body, p.filter), src, sinks=[viewer], realtime=True, duration_s=seconds,
                    sound=speaker, beat_sound=True)
        t = time.perf_counter()
        s.run()
        wall = time.perf_counter() - t
    finally:
        viewer.close()
    ct = np.array(s.compute_times) * 1000
    print(f"  window + figures + sound ({'Xvfb, software GL' if xvfb else 'display ' + os.environ['DISPLAY']}):")
    print(f"    compute per 0.1 s frame: median {np.median(ct):.2f} ms, 99th percentile {np.percentile(ct, 99):.2f} ms"
          f" (target: 99th < 5 ms)")
    print(f"    window: {viewer.display_hz:.0f} pictures synced per s, {viewer.overlays / wall:.1f} overlay updates"
          f" (texts, figures) per s; the robot shown {s.display_delay_s * 1000:.0f} ms behind the session clock")
    print(f"    sound: {speaker.summary()}")
    if speaker.pickups_s:
        pk = np.array(speaker.pickups_s) * 1000
        print(f"    a footstep known to the session -> mixed by the output callback: median {np.median(pk):.1f} ms,"
              f" 99th percentile {np.percentile(pk, 99):.1f} ms")


if __name__ == "__main__":
    from corob import fingerprint

    print(fingerprint.line(), flush=True)  # first, so that a copied output keeps where it was measured
    main()
