"""Headless videos of an evaluation: the MuJoCo offscreen renderer, frames to MP4 or a PNG strip.

Rendering attaches to a run from outside (an observer of :func:`corob.evaluate.rollout`), so
the loop itself never touches GL.  MuJoCo picks its GL backend when it is first imported:
on a machine without a display set ``MUJOCO_GL=egl`` (package libegl1) or ``osmesa``
(libosmesa6) before importing corob; the ``corob render`` command does that itself.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from corob import units
from corob.body import Body, make_renderer
from corob.errors import SetupError, UserError
from corob.evaluate import Schedule, rollout

__all__ = ["record_video", "write_frames", "check_output", "FORMATS"]

FORMATS = (".mp4", ".gif", ".png")


def check_output(out, name: str = "out") -> Path:
    """``out`` as a Path if a render can be written there (format by suffix, an existing folder), else a
    one-line ValueError naming ``name``; checked before anything is simulated."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise UserError(f"{name} must be a .mp4, .gif or .png file, got {str(out)!r}")
    folder = out.parent
    if not folder.is_dir():
        raise UserError(f"{name} {str(out)!r}: the folder {str(folder)!r} does not exist; create it first")
    if out.is_dir():
        raise UserError(f"{name} {str(out)!r} is a folder; give a file name ending in .mp4, .gif or .png")
    if not os.access(folder, os.W_OK):
        raise UserError(f"{name} {str(out)!r}: the folder {str(folder)!r} is not writable")
    return out


def _temporary(out: Path) -> Path:
    """A fresh name beside ``out`` with its suffix (the writers pick the format by it); moved into place
    when complete, so an interrupted or failed render never leaves a broken file under ``out``."""
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}-", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)  # the permissions a plain open() would have given
    return Path(tmp)


def write_frames(frames, out, fps: float) -> Path:
    """Write RGB frames (each (H, W, 3) uint8) as ``.mp4``/``.gif``, or as one ``.png`` strip.

    A PNG contact sheet lays up to 8 evenly spaced frames in rows of 4.  ``frames`` may be any
    iterable for video (it is consumed one frame at a time); the file appears under ``out``
    only once complete.
    """
    out = check_output(out)
    tmp = _temporary(out)
    try:
        _write(frames, tmp, fps, out)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def _write(frames, out: Path, fps: float, shown: Path) -> None:
    if out.suffix.lower() == ".png":
        frames = list(frames)
    it = iter(frames)
    first = next(it, None)
    if first is None:
        raise UserError("no frames to write")
    if out.suffix.lower() == ".png":
        try:
            import imageio.v3 as iio
        except ImportError:
            raise SetupError("writing PNG needs imageio: pip install 'corob[render]'") from None
        idx = np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int)
        tiles = [frames[i] for i in idx]
        cols = min(4, len(tiles))
        tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % cols)
        rows = [np.concatenate(tiles[r:r + cols], axis=1) for r in range(0, len(tiles), cols)]
        iio.imwrite(out, np.concatenate(rows, axis=0))
        return
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise SetupError("writing video needs imageio and imageio-ffmpeg: pip install 'corob[render]'") from None
    kwargs = {"fps": fps}
    if out.suffix.lower() == ".mp4":
        kwargs.update(codec="libx264", quality=7, macro_block_size=8)
    try:
        w = imageio.get_writer(out, **kwargs)
    except Exception as e:  # a missing ffmpeg backend surfaces here
        raise SetupError(f"cannot write {shown}: {e}. MP4 needs imageio-ffmpeg: pip install 'corob[render]'") from e
    with w:
        w.append_data(first)
        for f in it:
            w.append_data(f)


def record_video(genome, body: Body, schedule: Schedule, out, *, seed: int = 111, filter=None, stimulus=None,
                 fps: int = 20, width: int = 640, height: int = 480, filter_seed=None, adaptive=None):
    """Run a rollout, render it from the tracking camera at ``fps``, write ``out``; returns (path, rollout).

    ``adaptive``: a preset's adaptive time scale (:mod:`corob.adaptive`), as it is played.

    Video frames go to the encoder as they are rendered (memory does not grow with the duration);
    a PNG strip keeps only its 8 evenly spaced frames.  The file is written under a temporary
    name beside ``out`` and moved into place when complete.
    """
    from corob import checks

    out = check_output(out)
    steps_per_s = int(round(body.substeps / units.DECISION_S))
    fps = checks.FPS.check(fps, "fps")
    width, height = checks.PIXELS.check(width, "width"), checks.PIXELS.check(height, "height")
    per_frame = steps_per_s // fps  # physics steps between video frames
    if per_frame < 1 or steps_per_s % fps:
        divisors = [d for d in range(1, 101) if steps_per_s % d == 0]
        raise UserError(f"fps must divide {steps_per_s} (physics steps per second): one of "
                         f"{', '.join(map(str, divisors))}, got {fps}")
    if schedule.frames < 1:
        raise UserError(f"the schedule must hold at least one decision, got {schedule.frames}")
    n_total = schedule.frames * body.substeps // per_frame  # frames the observer will see at most
    png = out.suffix.lower() == ".png"
    keep = set(np.linspace(0, max(n_total - 1, 0), min(8, max(n_total, 1))).round().astype(int).tolist())
    renderer, render = make_renderer(body, width, height)
    tmp = _temporary(out)
    try:
        if png:
            kept: list = []
            count = [0]

            def observe(b, j):
                if count[0] in keep:
                    kept.append(render())
                count[0] += 1

            r = rollout(genome, body, schedule, seed=seed, filter=filter, stimulus=stimulus,
                        filter_seed=filter_seed, observer=observe, observe_every=per_frame, adaptive=adaptive)
            _write(kept, tmp, fps, out)
        else:
            r = _record_streaming(genome, body, schedule, tmp, out, render, fps, per_frame, seed=seed,
                                  filter=filter, stimulus=stimulus, filter_seed=filter_seed, adaptive=adaptive)
        os.replace(tmp, out)
    finally:
        renderer.close()
        if tmp.exists():
            tmp.unlink()
    return out, r


def _record_streaming(genome, body, schedule, tmp: Path, out: Path, render, fps, per_frame, **kw):
    """The rollout with each rendered frame appended to the open video writer at once."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise SetupError("writing video needs imageio and imageio-ffmpeg: pip install 'corob[render]'") from None
    kwargs = {"fps": fps}
    if out.suffix.lower() == ".mp4":
        kwargs.update(codec="libx264", quality=7, macro_block_size=8)
    try:
        w = imageio.get_writer(tmp, **kwargs)
    except Exception as e:  # a missing ffmpeg backend surfaces here
        raise SetupError(f"cannot write {out}: {e}. MP4 needs imageio-ffmpeg: pip install 'corob[render]'") from e
    with w:
        return rollout(genome, body, schedule, observer=lambda b, j: w.append_data(render()),
                       observe_every=per_frame, **kw)
