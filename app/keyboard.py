"""Taps from keys: :class:`TapSource` (an OnsetSource fed by ``tap()``), :class:`TerminalTaps`
and :class:`WindowKeyTaps`.

A tap's time is the ``time.perf_counter()`` of the key event, taken by whoever sees the event
(the window's own key listener, the viewer's key callback, or the terminal reader here) and
handed to ``tap(t)``.  The viewer's key callback runs when MuJoCo's render loop polls its
events, once per rendered frame: under a software GL that is every 0.1-0.2 s, and taps sent
0.52 s apart +-3 % arrived 0.32-0.71 s apart, a beat no one could follow.
:class:`WindowKeyTaps` reads the window's key presses from the X server on a connection of its
own, stamped with the server's own event times, so a tap is placed to the millisecond however
slowly the window draws.
"""

from __future__ import annotations

import collections
import math
import os
import select
import sys
import threading
import time

import numpy as np

from corob.errors import UserError

__all__ = ["TapSource", "TerminalTaps", "WindowKeyTaps", "KeyboardInputError"]


class KeyboardInputError(UserError, RuntimeError):
    """Terminal key input is not possible here (stdin is not a terminal)."""


class TapSource:
    """Onsets from taps: ``tap(t)`` with the ``perf_counter()`` time of the key event.

    Taps before ``start()`` have no place on the session clock and are dropped; taps closer
    than ``min_interval_s`` to the previous one are key auto-repeat or a double strike and
    are dropped too.  ``offline(d)`` returns the taps received so far in this session (a replay,
    also after ``stop()``), since taps cannot be known ahead.
    """

    period_hint_s = None
    latency_s = 0.0

    def __init__(self, name: str = "keyboard (space)", min_interval_s: float = 0.05):
        if isinstance(min_interval_s, bool) or not isinstance(min_interval_s, (int, float)) or not min_interval_s >= 0:
            raise UserError(f"min_interval_s must be a number of seconds >= 0, got {min_interval_s!r}")
        self.name = name
        self.min_interval_s = float(min_interval_s)
        self._t0: float | None = None
        self._queue: collections.deque = collections.deque()  # appends and pops are thread-safe
        self._all: list[float] = []
        self._last = -float("inf")
        self._lock = threading.Lock()

    def tap(self, t: float | None = None) -> None:
        """Record a tap at ``perf_counter()`` time ``t`` (None: now); callable from any thread."""
        t = time.perf_counter() if t is None else float(t)
        t0 = self._t0
        if t0 is None:
            return
        with self._lock:
            if t - self._last < self.min_interval_s:
                return
            self._last = t
        self._queue.append(t - t0)

    def start(self, t0: float) -> None:
        """Begin a session at ``t0``: the taps of an earlier session are on another clock and are forgotten."""
        with self._lock:
            self._t0 = float(t0)
            self._last = -float("inf")
            self._queue.clear()
            self._all = []

    def poll(self) -> list[float]:
        with self._lock:
            out = []
            while self._queue:
                out.append(self._queue.popleft())
            self._all.extend(out)
        return out

    def stop(self) -> None:
        self._t0 = None

    def offline(self, duration_s: float) -> np.ndarray:
        self.poll()
        with self._lock:
            t = np.asarray(sorted(self._all), dtype=np.float64)
        return t[(t >= 0) & (t < duration_s)]


#: Terminal escape sequences of the keys the session's controls know, by name.
_ESCAPES = {"\x1b[A": "up", "\x1b[B": "down", "\x1b[C": "right", "\x1b[D": "left",
            "\x1bOA": "up", "\x1bOB": "down", "\x1bOC": "right", "\x1bOD": "left"}


class TerminalTaps:
    """Read single key presses from a terminal in a thread: space calls ``on_tap(t)`` with the
    ``perf_counter()`` time the key was read, other keys call ``on_key(name)`` (a character,
    or ``up``/``down``/``left``/``right``).

    The terminal is put in cbreak mode (no line buffering, no echo) rather than full raw mode,
    so Ctrl-C still interrupts; ``stop()`` restores it.  ``fd`` defaults to stdin; anything
    that is not a TTY is refused with :class:`KeyboardInputError`.
    """

    def __init__(self, on_tap=None, on_key=None, *, fd: int | None = None):
        self.on_tap = on_tap
        self.on_key = on_key
        self.fd = sys.stdin.fileno() if fd is None else int(fd)
        if not os.isatty(self.fd):
            raise KeyboardInputError("keyboard taps in the terminal need an interactive terminal, and stdin is "
                                     "not one; tap in the viewer window instead, or use --input FILE or "
                                     "metronome:BPM")
        self._saved = None
        self._thread = None
        self._stop = threading.Event()

    def start(self) -> "TerminalTaps":
        import termios
        import tty

        if self._thread is not None:
            return self
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self._stop.clear()
        self._thread = threading.Thread(target=self._read, name="corob-keys", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        import termios

        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=1.0)
        saved, self._saved = self._saved, None
        if saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, saved)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()

    def _read(self) -> None:
        while not self._stop.is_set():
            # A timeout so that stop() is noticed without a key press.
            ready, _, _ = select.select([self.fd], [], [], 0.05)
            if not ready:
                continue
            t = time.perf_counter()
            try:
                data = os.read(self.fd, 64).decode("utf-8", "replace")
            except OSError:  # the terminal went away
                return
            if not data:
                return
            for key in _split_keys(data):
                if key == " ":
                    if self.on_tap is not None:
                        self.on_tap(t)
                elif self.on_key is not None:
                    self.on_key(key)


def _split_keys(data: str) -> list[str]:
    """Characters and known escape sequences of one read, as key names."""
    keys, i = [], 0
    while i < len(data):
        seq = data[i:i + 3]
        if seq in _ESCAPES:
            keys.append(_ESCAPES[seq])
            i += 3
        else:
            keys.append(data[i])
            i += 1
    return keys


class WindowKeyTaps:
    """Space-bar presses in this process's X11 windows, read from the X server on a thread of their own.

    ``WindowKeyTaps(on_tap).start()`` returns False (and does nothing) where it cannot work: no
    X display (Wayland without Xwayland, macOS, Windows), or no python-xlib; the caller then
    keeps its window's own key callback.  X delivers a key press to the window with the focus,
    to every client that asked for it, so this sees exactly the presses the window sees.  The
    tap's time is the event's server time (milliseconds), put on the ``perf_counter`` clock by
    the smallest offset seen so far: the delivery delay is then at most a millisecond or two.
    """

    #: How long to wait for the window to be mapped, s.
    FIND_S = 10.0

    def __init__(self, on_tap, pid: int | None = None):
        self.on_tap = on_tap
        self.pid = os.getpid() if pid is None else int(pid)
        self.active = False
        self.presses = 0
        self._stop = threading.Event()
        self._thread = None
        self._display = None

    def start(self) -> bool:
        if not os.environ.get("DISPLAY"):
            return False
        try:
            from Xlib import display as xdisplay
        except ImportError:
            return False
        try:
            self._display = xdisplay.Display()
        except Exception:  # noqa: BLE001 - no X server to talk to: the window's callback it is
            return False
        self._thread = threading.Thread(target=self._run, name="corob-keys", daemon=True)
        self._thread.start()
        return True

    def _windows(self):
        from Xlib import X, error

        d = self._display
        pid_atom = d.intern_atom("_NET_WM_PID")
        found, todo = [], [d.screen().root]
        while todo:
            w = todo.pop()
            try:
                prop = w.get_full_property(pid_atom, X.AnyPropertyType)
                if prop is not None and len(prop.value) and int(prop.value[0]) == self.pid:
                    found.append(w)
                todo.extend(w.query_tree().children)
            except error.XError:
                continue  # a window that went away meanwhile
        return found

    def _run(self) -> None:
        import select as _select

        from Xlib import X, XK

        d = self._display
        deadline = time.monotonic() + self.FIND_S
        windows = []
        while not windows and not self._stop.is_set() and time.monotonic() < deadline:
            windows = self._windows()
            if not windows:
                time.sleep(0.1)
        if not windows:
            d.close()
            return
        for w in windows:
            w.change_attributes(event_mask=X.KeyPressMask)
        d.sync()
        space = d.keysym_to_keycode(XK.XK_space)
        offset = math.inf
        self.active = True
        try:
            while not self._stop.is_set():
                if not d.pending_events():
                    _select.select([d.fileno()], [], [], 0.05)
                    if not d.pending_events():
                        continue
                ev = d.next_event()
                now = time.perf_counter()
                if ev.type != X.KeyPress or ev.detail != space:
                    continue
                offset = min(offset, now - ev.time / 1000.0)
                self.presses += 1
                self.on_tap(ev.time / 1000.0 + offset)
        finally:
            self.active = False
            d.close()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

