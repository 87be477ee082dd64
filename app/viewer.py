"""The MuJoCo window as a session sink: a robot to watch fall into step, and keys for taps.

What a person sees: the robot from a camera that follows it, MuJoCo's own panels hidden
(Tab and Shift+Tab still toggle them), the live numbers top left, the keys bottom left,
three live figures in a column on the right (the last seconds of impulses and the filtered
input I_f; the four leg neurons; the sync score and PLV), a lamp above the robot that
lights at every beat, and a flash on the floor under each foot as it lands, in the leg's
colour.

Time: the session computes a decision once all its onsets have arrived, so the window
shows the robot ``session.display_delay_s`` (about 0.13 s) behind the session clock, and
plays each decision back physics step by physics step on its own display thread, at the
screen's pace, rather than jumping once per 0.1 s decision.  The sound (:mod:`app.sound`)
runs on the same delay, so a footstep is heard as its flash is seen.  The window has its
own ``MjData``: the simulation never waits for the render thread, and nothing the window
does can touch the physics.

The key callback only timestamps and queues: a space bar is a tap, stamped with
``time.perf_counter()`` at the key event; the other keys change the live controls.
"""

from __future__ import annotations

import bisect
import collections
import os
import threading
import time

import numpy as np

from corob import units
from corob.errors import SetupError
# The lamp, the flashes and their colours are drawn as the videos draw them (one home: corob.media.video).
from corob.media.video import BEAT_LIT_S, FLASH_S, LEG_RGBA, add_flash, add_lamp

from .session import lock_text

__all__ = ["KEYS", "HELP", "Viewer", "display_available", "BEAT_LIT_S", "FLASH_S", "LEG_RGBA"]

#: GLFW key codes the viewer understands, and what they do.
KEYS = {32: "tap", 265: "up", 264: "down", 263: "left", 262: "right", 82: "r", 80: "p", 83: "s", 78: "n"}
#: The keys, on two lines: one line ran under the figures' column in a window of the default size.
HELP = "space tap | up/down I_DC | left/right theta_C | S stimulus\nP pause | R reset | N next preset | Tab panels"
#: Seconds of history in the impulse and leg figures; in the sync figure.
FIGURE_S = 4.0
SYNC_FIGURE_S = 30.0
DISPLAY_HZ = 60.0


def display_available() -> bool:
    """Whether a window can open (an X or Wayland display is set)."""
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _History:
    """What the window has been given, by session time: a short record for playback, figures and flashes."""

    def __init__(self, keep_s: float = SYNC_FIGURE_S + 1.0):
        self.frames: collections.deque = collections.deque(maxlen=int(FIGURE_S / units.DECISION_S) + 20)
        self.starts: collections.deque = collections.deque(maxlen=self.frames.maxlen)
        self.beats: collections.deque = collections.deque(maxlen=512)
        self.steps: collections.deque = collections.deque(maxlen=512)
        self.sync: collections.deque = collections.deque(maxlen=int(keep_s / units.DECISION_S))
        self.texts = None

    def frame_at(self, t_s: float):
        """The frame whose decision covers ``t_s``, or the latest earlier one, or None."""
        i = bisect.bisect_right(list(self.starts), t_s) - 1
        return self.frames[i] if i >= 0 else None


class Viewer:
    """A session sink showing the robot; ``on_tap(t)`` and ``on_key(name)`` receive the keys.

    ``show_ui``: MuJoCo's left and right panels at the start (off: the window is for
    watching).  ``x_keys``: read the space bar from the X server (:class:`app.keyboard.WindowKeyTaps`)
    where there is one, not from the render loop's key callback.  After :meth:`start`, :attr:`lamp_log` holds ``(session time shown, lamp on)``
    for every displayed picture and :attr:`syncs` counts them (the tests read both).
    """

    def __init__(self, body, *, on_tap=None, on_key=None, title_lines=(), show_ui: bool = False, texts=None,
                 figures=None, help_text: str = HELP, x_keys: bool = True):
        import mujoco
        import mujoco.viewer

        # Hooks for a window showing more than one robot (app.duet): ``texts(rec, scores)`` gives the
        # top-left (labels, values); ``figures`` the three figures' (title, line names).
        self._texts_of = texts

        self.body = body
        self.on_tap = on_tap
        self.on_key = on_key
        self.title_lines = list(title_lines)
        self.help_text = help_text  # the keys this window's caller acts on
        self._last_event = ""
        self._hist = _History()
        self._hist_lock = threading.Lock()
        self._clock = None
        self._delay_s = units.DECISION_S
        self._thread = None
        self._stop = threading.Event()
        self.lamp_log: list[tuple[float, bool]] = []
        self.syncs = 0
        self.display_started: float | None = None
        # The window's own copy of the state: the physics never waits for the render thread.
        self.data = mujoco.MjData(body.model)
        self.data.qpos[:] = body.data.qpos
        mujoco.mj_forward(body.model, self.data)
        before = set(threading.enumerate())
        try:
            self.handle = mujoco.viewer.launch_passive(body.model, self.data, key_callback=self._key,
                                                       show_left_ui=show_ui, show_right_ui=show_ui)
        except Exception as e:
            raise SetupError(f"cannot open the MuJoCo viewer ({e}); use --headless to record an .rrd instead, "
                               "or run under a display (e.g. xvfb-run)") from e
        # MuJoCo's render thread: it must have finished (simulate.destroy()) before the
        # interpreter's exit runs glfw.terminate, or the process aborts on a held mutex.
        self._render_threads = [t for t in threading.enumerate() if t not in before]
        with self.handle.lock():
            cam = self.handle.cam
            cam.type = mujoco.mjtCamera.mjCAMERA_TRACKING
            cam.trackbodyid = body.base_body_id
            cam.distance = 2.6 * body.morphology.height_norm_m / 0.279 + 0.2
            cam.elevation = -18.0
            cam.azimuth = 135.0
        self._figures = _Figures(figures)
        self._xkeys = None
        if on_tap is not None and x_keys:
            from .keyboard import WindowKeyTaps

            keys = WindowKeyTaps(on_tap)
            self._xkeys = keys if keys.start() else None
        self._overlay = None
        self._overlay_lock = threading.Lock()
        self._overlay_thread = None
        self.overlays = 0  # overlay (texts and figures) updates handed to the window
        # Until the session's clock starts (the sound output settling, the CPG's burn-in) say so.
        self.handle.set_texts([(mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                                "corob", "starting...")])

    # -- keys ----------------------------------------------------------------------------

    def _key(self, keycode: int) -> None:
        t = time.perf_counter()  # the tap's time is the key event's, not when the session reads it
        name = KEYS.get(keycode)
        if name == "tap":
            # Where the X server is read directly (app.keyboard.WindowKeyTaps), the tap is its:
            # this callback comes only when the render loop polls, up to a frame late.
            if self.on_tap is not None and not (self._xkeys is not None and self._xkeys.active):
                self.on_tap(t)
        elif name is not None and self.on_key is not None:
            self.on_key(name)

    @property
    def running(self) -> bool:
        return self.handle.is_running()

    def lock(self):
        return self.handle.lock()

    # -- session sink --------------------------------------------------------------------

    def start(self, session) -> None:
        """The session's clock has started: show its robot ``display_delay_s`` behind it."""
        self._clock = session.to_session_time
        self._delay_s = float(session.display_delay_s)
        if self._thread is None:
            self._thread = threading.Thread(target=self._display_loop, name="corob-window", daemon=True)
            self._thread.start()
            self._overlay_thread = threading.Thread(target=self._overlay_loop, name="corob-overlay", daemon=True)
            self._overlay_thread.start()

    def frame(self, rec, scores: dict, body) -> None:
        if self._texts_of is not None:
            left, right = self._texts_of(rec, scores)
        else:
            left, right = self._texts(rec, scores)
        with self._hist_lock:
            h = self._hist
            h.frames.append(rec)
            h.starts.append(rec.t_s)
            h.beats.extend(rec.onsets)
            h.steps.extend(rec.touchdowns)
            h.sync.append((rec.t_s + units.DECISION_S, float(scores.get("sync", 0.0)), float(scores.get("plv", 0.0))))
            h.texts = (left, right)
        if self._thread is None:  # not started by a session (a bare sink): show the latest state at once
            self._show(rec.t_s + units.DECISION_S - 1e-9)

    @staticmethod
    def _texts(rec, scores: dict) -> tuple[str, str]:
        c = rec.controls
        left = "\n".join(["I_DC", "theta_C", "stimulus", "gait period", "sync", "PLV", "n:m", "timing", "in step"])
        right = "\n".join([
            f"{c['i_dc']:.2f}", f"{c['theta_c']:+.3f}", "on" if c["stimulus_on"] else "off",
            f"{scores.get('gait_period_s', 0.0):.3f} s", f"{scores.get('sync', 0.0):.3g}",
            f"{scores.get('plv', 0.0):.2f}", scores.get("nm") or "-",
            "BEHIND REAL TIME by %.0f ms" % (rec.behind_s * 1000) if rec.behind_s > 0.05 else "on time",
            lock_text(scores),
        ])
        return left, right

    def event(self, text: str, level: str = "INFO") -> None:
        self._last_event = text

    # -- display -------------------------------------------------------------------------

    def _overlay_loop(self) -> None:
        """Texts and figures, on their own thread: handing them over waits for the render thread to
        take them (a whole rendered frame, about 0.15 s under a software GL), which must not hold
        up the robot's motion."""
        import mujoco

        while not self._stop.is_set() and self.handle.is_running():
            with self._overlay_lock:
                job, self._overlay = self._overlay, None
            if job is None:
                time.sleep(0.005)
                continue
            texts, fig_frames, sync, t_show, lamp = job
            try:
                if texts is not None:
                    self.handle.set_texts([
                        (mujoco.mjtFontScale.mjFONTSCALE_150, mujoco.mjtGridPos.mjGRID_TOPLEFT, texts[0], texts[1]),
                        (mujoco.mjtFontScale.mjFONTSCALE_100, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT,
                         "\n".join(self.title_lines + [self.help_text]), self._last_event),
                    ])
                vp = self.handle.viewport
                if vp is not None and vp.width > 0:
                    self.handle.set_figures(self._figures.update(vp, fig_frames, sync, t_show, lamp))
                self.overlays += 1
            except Exception as e:  # the window must never take the session down; say it
                self._last_event = f"window: {type(e).__name__}: {e}"

    def _display_loop(self) -> None:
        period = 1.0 / DISPLAY_HZ
        self.display_started = time.perf_counter()
        next_t = time.perf_counter()
        while not self._stop.is_set() and self.handle.is_running():
            now = time.perf_counter()
            try:
                self._show(self._clock(now) - self._delay_s)
            except Exception as e:  # the window must never take the session down; say it once
                self._last_event = f"window: {type(e).__name__}: {e}"
            next_t += period
            time.sleep(max(0.0, next_t - time.perf_counter()))
            if time.perf_counter() - next_t > 0.5:
                next_t = time.perf_counter()  # a stall (machine busy): do not try to catch up

    def _show(self, t_show: float) -> None:
        """Put the state at session time ``t_show`` into the window and sync it."""
        import mujoco

        m = self.body.model
        with self._hist_lock:
            h = self._hist
            rec = h.frame_at(t_show)
            beats = [t for t in h.beats if t_show - BEAT_LIT_S <= t <= t_show]
            steps = [(t, g) for t, g in h.steps if t_show - FLASH_S <= t <= t_show]
            texts = h.texts
            fig_frames = [f for f in h.frames if f.t_s <= t_show and f.t_s >= t_show - FIGURE_S - units.DECISION_S]
            sync = [s for s in h.sync if s[0] <= t_show]
        lamp = bool(beats)
        with self.handle.lock():
            d = self.data
            if rec is not None and rec.qpos_steps is not None and len(rec.qpos_steps):
                k = int((t_show - rec.t_s) / self.body.timestep_s)
                d.qpos[:] = rec.qpos_steps[min(max(k, 0), len(rec.qpos_steps) - 1)]
                mujoco.mj_forward(m, d)
            self._draw_markers(lamp, steps, t_show)
        with self._overlay_lock:
            self._overlay = (texts, fig_frames, sync, t_show, lamp)
        self.handle.sync()
        self.syncs += 1
        if len(self.lamp_log) < 200_000:
            self.lamp_log.append((t_show, lamp))

    def _draw_markers(self, lamp: bool, steps, t_show: float) -> None:
        """The beat lamp above the robot and the touchdown flashes, as the scene's user geoms."""
        scn = self.handle.user_scn
        scn.ngeom = 0
        d = self.data
        hn = self.body.morphology.height_norm_m
        add_lamp(scn, d.xpos[self.body.base_body_id], lamp, 0.045 * hn / 0.279 + 0.01, 1.1 * hn)
        feet = d.geom_xpos[self.body.foot_geom_ids]
        for t, leg in steps:
            # a scene of several robots numbers its feet 4 robot + leg
            add_flash(scn, feet[leg], LEG_RGBA[leg % 4], t_show - t)

    def close(self) -> None:
        self._stop.set()
        if self._xkeys is not None:
            self._xkeys.stop()
        # Both threads end before the window does: the overlay thread may be waiting for the
        # render thread to take its figures, and closing under it crashes the process.
        for th in (self._thread, self._overlay_thread):
            if th is not None:
                th.join(timeout=5.0)
        self.handle.close()
        for th in self._render_threads:
            th.join(timeout=10.0)

    @property
    def display_hz(self) -> float:
        """Pictures synced per second since the display started."""
        if self.display_started is None:
            return 0.0
        return self.syncs / max(1e-9, time.perf_counter() - self.display_started)


class _Figures:
    """The three live figures (MuJoCo's own ``MjvFigure``), laid out in a right-hand column."""

    LABELS = (("beats: impulses, filtered input I_f", ["impulse", "I_f"]),
              ("leg neurons u_A (LH RH LF RF)", ["LH", "RH", "LF", "RF"]),
              ("entrainment: sync, PLV", ["sync", "PLV"]))

    def __init__(self, labels=None):
        import mujoco

        self.mj = mujoco
        self.stim, self.legs, self.sync = (mujoco.MjvFigure() for _ in range(3))
        self.max_pnt = self.stim.linedata.shape[1] // 2
        for fig, (title, names) in zip((self.stim, self.legs, self.sync), labels or self.LABELS):
            mujoco.mjv_defaultFigure(fig)
            fig.title = title
            for i, n in enumerate(names):
                fig.linename[i] = n
            fig.flg_extend = 1
            fig.flg_legend = 1
            fig.gridsize = (5, 3)
            fig.figurergba[:] = (0.05, 0.05, 0.08, 0.6)
            fig.panergba[:] = (0.05, 0.05, 0.08, 0.6)
            fig.legendrgba[:] = (0.0, 0.0, 0.0, 0.3)
        for i, rgba in enumerate(LEG_RGBA):
            self.legs.linergb[i] = rgba[:3]
        self.stim.linergb[0] = (1.0, 0.92, 0.1)
        self.stim.linergb[1] = (0.9, 0.9, 0.9)
        self.sync.linergb[0] = (0.4, 0.9, 1.0)
        self.sync.linergb[1] = (1.0, 0.5, 0.8)
        self.sync.range[1][:] = (0.0, 1.5)

    def _line(self, fig, i, x, y) -> None:
        n = min(len(x), self.max_pnt)
        x, y = np.asarray(x)[-n:], np.asarray(y)[-n:]
        fig.linepnt[i] = n
        if n:
            data = fig.linedata[i]
            data[0:2 * n:2] = x
            data[1:2 * n:2] = y

    def update(self, vp, frames, sync, t_show: float, lamp: bool):
        mj = self.mj
        if frames:
            t = np.concatenate([f.t_s + units.STEP_S * np.arange(len(f.stim)) for f in frames]) - t_show
            keep = t <= 0
            stim = np.concatenate([f.stim for f in frames])[keep]
            lp = np.concatenate([f.lowpass for f in frames])[keep]
            ua = np.concatenate([f.u[:, :, 0] for f in frames])[keep]
            t = t[keep]
            self._line(self.stim, 0, t, stim)
            top = max(1.0, float(np.max(lp)) if lp.size else 1.0)
            self._line(self.stim, 1, t, lp / top)
            for leg in range(4):
                self._line(self.legs, leg, t, ua[:, leg])
        self.stim.range[0][:] = (-FIGURE_S, 0.0)
        self.legs.range[0][:] = (-FIGURE_S, 0.0)
        self.stim.figurergba[:] = (0.35, 0.3, 0.02, 0.75) if lamp else (0.05, 0.05, 0.08, 0.6)
        if sync:
            s = np.asarray(sync)
            self._line(self.sync, 0, s[:, 0] - t_show, np.clip(s[:, 1], 0, 1.5))
            self._line(self.sync, 1, s[:, 0] - t_show, s[:, 2])
        self.sync.range[0][:] = (-SYNC_FIGURE_S, 0.0)
        w = max(1, int(vp.width * 0.3))
        hgt = max(1, vp.height // 3)
        x = vp.left + vp.width - w
        return [(mj.MjrRect(x, vp.bottom + 2 * hgt, w, hgt), self.stim),
                (mj.MjrRect(x, vp.bottom + hgt, w, hgt), self.legs),
                (mj.MjrRect(x, vp.bottom, w, hgt), self.sync)]
