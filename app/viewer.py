"""The MuJoCo passive viewer as a session sink: the robot in a window, keys for taps and controls.

MuJoCo's viewer runs its own render thread; the session steps the physics under
``handle.lock()`` and calls ``sync()`` once a decision (the pattern of ``mujoco.viewer``'s own
loop).  The key callback only timestamps and queues: a space bar is a tap, stamped with
``time.perf_counter()`` at the key event; the other keys change the live controls.
"""

from __future__ import annotations

import os
import time

__all__ = ["KEYS", "Viewer", "display_available"]

#: GLFW key codes the viewer understands, and what they do.
KEYS = {32: "tap", 265: "up", 264: "down", 263: "left", 262: "right", 82: "r", 80: "p", 83: "s", 78: "n"}
HELP = "space tap | up/down I_DC | left/right theta_C | S stimulus | P pause | R reset | N next preset"


def display_available() -> bool:
    """Whether a window can open (an X or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Viewer:
    """A session sink showing the robot; ``on_tap(t)`` and ``on_key(name)`` receive the keys."""

    def __init__(self, body, *, on_tap=None, on_key=None, title_lines=()):
        import mujoco.viewer

        self.body = body
        self.on_tap = on_tap
        self.on_key = on_key
        self.title_lines = list(title_lines)
        self._last_event = ""
        self._behind = 0.0
        try:
            self.handle = mujoco.viewer.launch_passive(body.model, body.data, key_callback=self._key)
        except Exception as e:
            raise RuntimeError(f"cannot open the MuJoCo viewer ({e}); use --headless to record an .rrd instead, "
                               "or run under a display (e.g. xvfb-run)") from e

    def _key(self, keycode: int) -> None:
        t = time.perf_counter()  # the tap's time is the key event's, not when the session reads it
        name = KEYS.get(keycode)
        if name == "tap":
            if self.on_tap is not None:
                self.on_tap(t)
        elif name is not None and self.on_key is not None:
            self.on_key(name)

    @property
    def running(self) -> bool:
        return self.handle.is_running()

    def lock(self):
        return self.handle.lock()

    def frame(self, rec, scores: dict, body) -> None:
        import mujoco

        c = rec.controls
        left = "\n".join(["I_DC", "theta_C", "stimulus", "gait period", "sync", "PLV", "n:m", "behind"])
        right = "\n".join([
            f"{c['i_dc']:.2f}", f"{c['theta_c']:+.3f}", "on" if c["stimulus_on"] else "off",
            f"{scores.get('gait_period_s', 0.0):.3f} s", f"{scores.get('sync', 0.0):.3g}",
            f"{scores.get('plv', 0.0):.2f}", scores.get("nm") or "-",
            "BEHIND REAL TIME by %.0f ms" % (rec.behind_s * 1000) if rec.behind_s > 0.05 else "on time",
        ])
        texts = [(mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT, left, right),
                 (mujoco.mjtFontScale.mjFONTSCALE_100, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                  "\n".join(self.title_lines + [HELP]), self._last_event)]
        self.handle.set_texts(texts)
        self.handle.sync()

    def event(self, text: str, level: str = "INFO") -> None:
        self._last_event = text

    def close(self) -> None:
        self.handle.close()
        # Let the viewer's render thread finish before the interpreter tears down: exiting
        # while it still holds its mutex aborts the process (seen under Xvfb).
        deadline = time.perf_counter() + 5.0
        while self.handle.is_running() and time.perf_counter() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)
