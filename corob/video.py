"""Headless videos of an evaluation: the MuJoCo offscreen renderer, frames to MP4 or a PNG strip.

Rendering attaches to a run from outside (an observer of :func:`corob.evaluate.rollout`), so
the loop itself never touches GL.  MuJoCo picks its GL backend when it is first imported:
on a machine without a display set ``MUJOCO_GL=egl`` (package libegl1) or ``osmesa``
(libosmesa6) before importing corob; the ``corob render`` command does that itself.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from corob import units
from corob.body import Body, make_renderer
from corob.evaluate import Schedule, rollout

__all__ = ["record_video", "write_frames"]


def write_frames(frames: list, out, fps: float) -> Path:
    """Write RGB frames (each (H, W, 3) uint8) as ``.mp4``/``.gif``, or as one ``.png`` strip.

    A PNG contact sheet lays up to 8 evenly spaced frames in rows of 4.
    """
    out = Path(out)
    if not frames:
        raise ValueError("no frames to write")
    if out.suffix.lower() == ".png":
        try:
            import imageio.v3 as iio
        except ImportError:
            raise RuntimeError("writing PNG needs imageio: pip install 'corob[render]'") from None
        idx = np.linspace(0, len(frames) - 1, min(8, len(frames))).round().astype(int)
        tiles = [frames[i] for i in idx]
        cols = min(4, len(tiles))
        tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % cols)
        rows = [np.concatenate(tiles[r:r + cols], axis=1) for r in range(0, len(tiles), cols)]
        iio.imwrite(out, np.concatenate(rows, axis=0))
        return out
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise ValueError(f"unsupported video format {out.suffix!r}; use .mp4, .gif or .png")
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise RuntimeError("writing video needs imageio and imageio-ffmpeg: pip install 'corob[render]'") from None
    kwargs = {"fps": fps}
    if out.suffix.lower() == ".mp4":
        kwargs.update(codec="libx264", quality=7, macro_block_size=8)
    try:
        with imageio.get_writer(out, **kwargs) as w:
            for f in frames:
                w.append_data(f)
    except Exception as e:  # a missing ffmpeg backend surfaces here
        raise RuntimeError(f"cannot write {out}: {e}. MP4 needs imageio-ffmpeg: pip install 'corob[render]'") from e
    return out


def record_video(genome, body: Body, schedule: Schedule, out, *, seed: int = 111, filter=None, stimulus=None,
                 fps: int = 20, width: int = 640, height: int = 480, filter_seed=None):
    """Run a rollout, render it from the tracking camera at ``fps``, write ``out``; returns (path, rollout)."""
    steps_per_s = int(round(body.substeps / units.DECISION_S))
    per_frame = steps_per_s // fps  # physics steps between video frames
    if per_frame < 1 or steps_per_s % fps:
        raise ValueError(f"fps must divide {steps_per_s} (physics steps per second), got {fps}")
    renderer, render = make_renderer(body, width, height)
    frames = []
    try:
        r = rollout(genome, body, schedule, seed=seed, filter=filter, stimulus=stimulus, filter_seed=filter_seed,
                    observer=lambda b, j: frames.append(render()), observe_every=per_frame)
    finally:
        renderer.close()
    return write_frames(frames, out, fps), r
