"""Headless videos of an evaluation: the MuJoCo offscreen renderer, frames to MP4 or a PNG strip.

Rendering attaches to a run from outside (an observer of :func:`corob.sim.evaluate.rollout`), so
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
from corob.errors import SetupError, UserError
from corob.sim.body import Body, make_renderer
from corob.sim.evaluate import Schedule, rollout

__all__ = ["record_video", "write_frames", "check_output", "mux_audio", "add_lamp", "add_flash", "add_geom", "FORMATS",
           "BEAT_LIT_S", "FLASH_S", "LEG_RGBA"]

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
    with _open_writer(out, fps, shown) as w:
        w.append_data(first)
        for f in it:
            w.append_data(f)


def _open_writer(path: Path, fps: float, shown: Path):
    """An imageio writer for ``path`` (.mp4 or .gif by its suffix); errors name ``shown``, the user's file."""
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise SetupError("writing video needs imageio and imageio-ffmpeg: pip install 'corob[render]'") from None
    kwargs = {"fps": fps}
    if path.suffix.lower() == ".mp4":
        kwargs.update(codec="libx264", quality=7, macro_block_size=8)
    try:
        return imageio.get_writer(path, **kwargs)
    except Exception as e:  # a missing ffmpeg backend surfaces here
        raise SetupError(f"cannot write {shown}: {e}. MP4 needs imageio-ffmpeg: pip install 'corob[render]'") from e


def record_video(genome, body: Body, schedule: Schedule, out, *, seed: int = 111, filter=None, stimulus=None,
                 fps: int = 20, width: int = 640, height: int = 480, filter_seed=None, adaptive=None,
                 overlay: bool = True, sound: bool = True):
    """Run a rollout, render it from the tracking camera at ``fps``, write ``out``; returns (path, rollout).

    ``adaptive``: a preset's adaptive time scale (:mod:`corob.model.adaptive`), as it is played.
    ``overlay``: what a person needs to see the rhythm, as in the app's window: a lamp above
    the robot lit for :data:`BEAT_LIT_S` after each impulse, a flash under each foot as it
    lands (in the leg's colour), and a strip under the 3D view with the last seconds of the
    impulses and the filtered input I_f, the four leg neurons u_A and the wavelet sync score.
    ``sound``: an MP4 gets an audio track of :mod:`corob.media.sonify` (a click at each impulse, a
    knock at each footstep, one pitch per leg), sample-accurate to the simulated time; picture
    and sound share one clock (the video's first frame is the run's start).

    The run is simulated twice, bit-identically: once to know the whole trace (the strip, the
    footsteps, the sound), once to render it.  Video frames go to the encoder as they are
    rendered (memory does not grow with the duration); a PNG strip keeps only its 8 evenly
    spaced frames.  The file is written under a temporary name beside ``out`` and moved into
    place when complete.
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
    kw = dict(seed=seed, filter=filter, stimulus=stimulus, filter_seed=filter_seed, adaptive=adaptive)
    track = _Track.of(genome, body, schedule, **kw) if (overlay or sound) else None
    n_total = schedule.frames * body.substeps // per_frame + 1  # frames the video will hold at most
    png = out.suffix.lower() == ".png"
    keep = set(np.linspace(0, max(n_total - 1, 0), min(8, max(n_total, 1))).round().astype(int).tolist())
    renderer, _ = make_renderer(body, width, height)
    painter = _Painter(body, renderer, track if overlay else None, width, height)
    tmp = _temporary(out)
    try:
        if png:
            kept: list = []
            count = [0]

            def observe(b, j):
                count[0] += 1
                if count[0] in keep or (count[0] == 1 and 0 in keep):
                    kept.append(painter.frame(count[0] * per_frame * b.timestep_s))

            r = rollout(genome, body, schedule, observer=observe, observe_every=per_frame, **kw)
            _write(kept, tmp, fps, out)
        else:
            r = _record_streaming(genome, body, schedule, tmp, out, painter, fps, per_frame, **kw)
            if sound and track is not None and out.suffix.lower() == ".mp4":
                _mux_sound(tmp, track, r.frames * units.DECISION_S + 1.0 / fps)
        os.replace(tmp, out)
    finally:
        renderer.close()
        if tmp.exists():
            tmp.unlink()
    return out, r


def _record_streaming(genome, body, schedule, tmp: Path, out: Path, painter, fps, per_frame, **kw):
    """The rollout with each rendered frame appended to the open video writer at once.

    The frame rendered after physics step ``(k + 1) per_frame`` shows time ``(k + 1) / fps``; the
    first one is written twice, so frame k of the video is the run at ``k / fps`` (picture and
    sound on one clock)."""
    w = _open_writer(tmp, fps, out)
    count = [0]

    def observe(b, j):
        count[0] += 1
        frame = painter.frame(count[0] * per_frame * b.timestep_s)
        if count[0] == 1:
            w.append_data(frame)
        w.append_data(frame)

    with w:
        return rollout(genome, body, schedule, observer=observe, observe_every=per_frame, **kw)


#: How long the beat lamp stays lit after an impulse, a foot's flash after it lands (s); the
#: window (app.viewer) and the duet's film show them the same way.
BEAT_LIT_S = 0.12
FLASH_S = 0.2
#: Leg colours, CPG order LH, RH, LF, RF, RGBA in 0..1 (the flashes, the window's figures, the strip).
LEG_RGBA = ((0.95, 0.35, 0.25, 1.0), (0.25, 0.65, 0.95, 1.0), (0.98, 0.78, 0.2, 1.0), (0.45, 0.85, 0.4, 1.0))
LEG_RGB = tuple(tuple(int(round(255 * c)) for c in rgba[:3]) for rgba in LEG_RGBA)  # 0..255, for the strip


def add_geom(scn, kind, size, pos, rgba) -> None:
    """One decoration in an ``MjvScene`` (a renderer's scene or a viewer's ``user_scn``); opaque ones glow."""
    import mujoco

    if scn.ngeom >= scn.maxgeom:
        return
    g = scn.geoms[scn.ngeom]
    mujoco.mjv_initGeom(g, kind, np.asarray(size, float), np.asarray(pos, float), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    g.emission = 0.9 if rgba[3] > 0.5 else 0.0
    scn.ngeom += 1


def add_flash(scn, foot_pos, rgb, age_s: float) -> None:
    """A foot's touchdown ``age_s`` ago: a disc on the floor under it, widening and fading over FLASH_S."""
    import mujoco

    fade = max(0.0, 1.0 - age_s / FLASH_S)
    p = np.array(foot_pos, dtype=float)
    p[2] = 0.003
    add_geom(scn, mujoco.mjtGeom.mjGEOM_CYLINDER, (0.03 + 0.03 * (1 - fade), 0.002, 0), p,
             (*rgb[:3], 0.3 + 0.7 * fade))


def add_lamp(scn, base_pos, lit: bool, radius_m: float, height_m: float) -> None:
    """The beat lamp, ``height_m`` above the robot's base: yellow and glowing when lit, a dim ball otherwise."""
    import mujoco

    add_geom(scn, mujoco.mjtGeom.mjGEOM_SPHERE, (radius_m, 0, 0), np.asarray(base_pos) + np.array([0, 0, height_m]),
             (1.0, 0.92, 0.1, 1.0) if lit else (0.35, 0.35, 0.35, 0.35))
#: Seconds of history the strip shows.
STRIP_S = 4.0


class _Track:
    """What the strip and the sound need, from one run of the loop: per CPG step the impulses,
    I_f, u_A of each leg and the wavelet sync; the beat times; the footsteps ``(t_s, leg)``."""

    @classmethod
    def of(cls, genome, body, schedule, **kw) -> "_Track":
        from corob.measures import analysis
        from corob.model.stimulus import lowpass
        from corob.sim.body import Footsteps

        feet = Footsteps(body.timestep_s)
        steps: list = []
        state = {"n": 0, "first": True}

        def observe(b, j):
            if state["first"]:
                feet.reset(b.foot_contacts())
                state["first"] = False
            c = b.foot_contacts()
            k, leg = feet.update(c[None, :])
            # read after a physics step, the contacts are those of the state it started from
            steps.extend((state["n"] * b.timestep_s, int(g)) for g in leg)
            state["n"] += 1

        r = rollout(genome, body, schedule, observer=observe, observe_every=1, **kw)
        t = cls()
        n = r.u.shape[0]
        t.t_steps = units.STEP_S * np.arange(1, n + 1)
        stim = kw.get("stimulus")
        t.stim = np.zeros(n) if stim is None else np.asarray(stim, dtype=float)[:n]
        t.beats = t.t_steps[t.stim > 0] - units.STEP_S  # an impulse at step k sounds at the step's start
        flt = kw.get("filter")
        t.lowpass = np.zeros(n)
        if flt is not None and stim is not None:
            from corob.model.cpg import CPG

            rate = CPG(genome, flt).filter.params.rate
            lp = lowpass(t.stim, rate)
            t.lowpass = lp / max(1.0, float(lp.max()))
        t.u_a = r.u[:, :, 0]
        t.sync = np.zeros(n)
        if t.beats.size >= 3:
            period = float(np.median(np.diff(t.beats)))
            t.sync[1:] = analysis.wavelet_sync(r.u, period, normalise=True)
        t.footsteps = steps
        return t


class _Painter:
    """One picture of the run at a time: the 3D view with the lamp and the flashes, and the strip."""

    def __init__(self, body, renderer, track, width: int, height: int):
        self.body, self.renderer, self.track = body, renderer, track
        self.width, self.height = width, height
        self.strip_h = 0 if track is None else max(48, (height // 3) // 8 * 8)

    def frame(self, t_s: float) -> np.ndarray:

        r = self.renderer
        r.update_scene(self.body.data, camera="track")
        if self.track is not None:
            self._markers(r.scene, t_s)
        img = r.render()
        if self.track is None:
            return img
        return np.concatenate([img, self._strip(t_s)], axis=0)

    def _markers(self, scn, t_s: float) -> None:
        tr = self.track
        d = self.body.data
        hn = self.body.morphology.height_norm_m
        lit = bool(np.any((tr.beats <= t_s + 1e-9) & (tr.beats > t_s - BEAT_LIT_S)))
        add_lamp(scn, d.xpos[self.body.base_body_id], lit, 0.03 * hn / 0.279 + 0.008, 0.9 * hn)
        feet = d.geom_xpos[self.body.foot_geom_ids]
        for t, leg in tr.footsteps:
            if t_s - FLASH_S < t <= t_s + 1e-9:
                add_flash(scn, feet[leg], LEG_RGBA[leg], t_s - t)

    def _strip(self, t_s: float) -> np.ndarray:
        from PIL import Image, ImageDraw

        tr = self.track
        w, h = self.width, self.strip_h
        im = Image.new("RGB", (w, h), (14, 14, 22))
        dr = ImageDraw.Draw(im)
        sel = (tr.t_steps > t_s - STRIP_S) & (tr.t_steps <= t_s + 1e-9)
        ts = tr.t_steps[sel]
        x = (w - 1) * (1.0 - (t_s - ts) / STRIP_S)
        row = h / 3.0
        label_w = 0

        def line(values, top, lo, hi, colour):
            if ts.size < 2:
                return
            y = top + row - 3 - (np.clip(values, lo, hi) - lo) / (hi - lo) * (row - 6)
            dr.line(list(zip(x.tolist(), y.tolist())), fill=colour, width=1)

        for k in range(3):
            dr.line([(0, k * row), (w, k * row)], fill=(45, 45, 60))
        # impulses: a tick per beat, I_f under it
        for xb in x[tr.stim[sel] > 0]:
            dr.line([(xb, 2), (xb, row - 2)], fill=(255, 235, 25), width=2)
        line(tr.lowpass[sel], 0, 0.0, 1.0, (220, 220, 220))
        for leg in range(4):
            line(tr.u_a[sel, leg], row, -3.0, 2.0, LEG_RGB[leg])
        line(tr.sync[sel], 2 * row, 0.0, 1.05, (100, 230, 255))
        font = _font(max(9, int(row * 0.28)))
        for k, text in enumerate(("beats: impulses, I_f", "leg neurons u_A  LH RH LF RF", "wavelet sync")):
            dr.text((4 + label_w, k * row + 2), text, fill=(235, 235, 235), font=font)
        dr.text((w - 4, 2), f"{t_s:.1f} s", fill=(235, 235, 235), font=font, anchor="ra")
        return np.asarray(im)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: one size only
        return ImageFont.load_default()


def mux_audio(video: Path, wav: Path, out: Path) -> Path:
    """``video`` (MP4) with ``wav`` as its AAC sound track, written to ``out`` (ffmpeg from imageio-ffmpeg)."""
    import subprocess

    try:
        import imageio_ffmpeg
    except ImportError:
        raise SetupError("a video with sound needs imageio-ffmpeg: pip install 'corob[render]'") from None
    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-i", str(video), "-i", str(wav),
           "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac", "-b:a", "160k", "-shortest", str(out)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        raise SetupError(f"ffmpeg could not add the sound track to {Path(video).name}: {p.stderr.strip()[-300:]}")
    return Path(out)


def _mux_sound(video: Path, track: "_Track", duration_s: float) -> None:
    """Put the run's sound (clicks at the impulses, footsteps) into ``video`` as its AAC audio track."""
    from corob.media.sonify import BEAT, mix, write_wav

    events = [(float(b), BEAT) for b in track.beats] + list(track.footsteps)
    wav = video.with_name(video.stem + "-sound.wav")
    muxed = video.with_name(video.stem + "-muxed.mp4")
    try:
        write_wav(wav, mix(events, duration_s))
        os.replace(mux_audio(video, wav, muxed), video)
    finally:
        for f in (wav, muxed):
            if f.exists():
                f.unlink()
