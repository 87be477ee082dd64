"""A virtual X screen for the window tests, on a display number Xvfb picks itself.

Fixed numbers collide when two test runs (or a run and a person's Xvfb) share a machine.
"""

from __future__ import annotations

import os
import subprocess


def start_xvfb(width: int = 1280, height: int = 800):
    """(the Xvfb process, its DISPLAY string), or (None, None) when Xvfb does not start."""
    r, w = os.pipe()
    try:
        proc = subprocess.Popen(["Xvfb", "-displayfd", str(w), "-screen", "0", f"{width}x{height}x24",
                                 "-nolisten", "tcp"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                pass_fds=(w,))
    finally:
        os.close(w)
    with os.fdopen(r) as f:
        number = f.readline().strip()
    if proc.poll() is not None or not number:
        proc.kill()
        return None, None
    return proc, f":{number}"
