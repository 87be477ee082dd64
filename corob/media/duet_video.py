"""A duet on film, with its sound: the robots side by side, their footsteps in their own voices.

:func:`record_duet` runs an :class:`corob.sim.duet.Ensemble` headless, the robots deaf to each other
until ``couple_at_s`` and hearing each other from then on, so the film shows (and one hears) the
two gaits drifting apart and then falling into step.  Each video frame is the display scene
(:class:`corob.sim.duet.Scene`) at that physics step from its tracking camera, with a flash under
each foot as it lands (the leg's colour, one shade per robot) and a caption: who is who, whether
they hear each other, and the n:m index between the first two over the last 6 s.

The sound is :func:`corob.media.sonify.mix` of every landing (``4 robot + leg`` kinds: each robot its
own voice), written as a WAV and muxed into the MP4 as an AAC track by the ffmpeg that
imageio-ffmpeg ships (``corob render``'s own audio track is the lead's; this module needs
nothing from it).  Everything is written under temporary names and moved into place complete.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from corob import units
from corob.errors import SetupError, UserError
from corob.sim import duet

from corob.media.video import FLASH_S, LEG_RGBA, add_flash, mux_audio

__all__ = ["record_duet", "mux_audio", "FLASH_S"]

#: The legs' colours (CPG order, corob.media.video's), shaded per robot in the film.
_LEG_RGB = np.array([rgba[:3] for rgba in LEG_RGBA])
#: Sliding window of the caption's n:m index (s), refreshed every second.
_INDEX_WINDOW_S = 6.0


def _caption(frame: np.ndarray, lines, font) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    draw = ImageDraw.Draw(img, "RGBA")
    pad, h = 8, font.size + 6
    draw.rectangle([0, 0, img.width, pad * 2 + h * len(lines)], fill=(0, 0, 0, 120))
    for i, (text, colour) in enumerate(lines):
        draw.text((pad, pad + i * h), text, fill=colour, font=font)
    return np.asarray(img)


def record_duet(presets, out, *, seconds: float = 30.0, couple_at_s: float = 8.0, coupling: duet.Coupling = duet.Coupling(),
                adaptive="auto", seeds=None, fps: int = 25, width: int = 960, height: int = 544,
                i_dc: float = 0.5) -> tuple[Path, dict]:
    """Film a duet (or group) of ``presets`` for ``seconds`` s into ``out`` (.mp4, with sound).

    The robots are deaf to each other before ``couple_at_s`` (0: coupled throughout) and hear each
    other with ``coupling`` after.  Returns the path and a summary: the n:m index and PLV between
    the first two robots over the last half of the uncoupled part and over the last half of the run,
    and the footsteps counted.
    """
    from corob.media.sonify import footstep_kind, mix, write_wav
    from corob.media.video import check_output, write_frames
    from corob.sim.body import make_renderer

    out = check_output(out)
    if out.suffix.lower() != ".mp4":
        raise UserError(f"a duet's film is an .mp4 (it has a sound track), got {str(out)!r}")
    presets = list(presets)
    if len(presets) < 2:
        raise UserError("a duet needs at least two presets")
    if not 0.0 <= couple_at_s < seconds:
        raise UserError(f"couple_at_s must be in [0, seconds), got {couple_at_s!r} with seconds {seconds!r}")
    robots, adapting = duet.ensemble_robots(presets, adaptive, coupling)
    n = len(robots)
    ens = duet.Ensemble(robots, coupling, record_steps=True, couple_from_s=couple_at_s)
    ens.reset(seeds if seeds is not None else [111 + 7 * i for i in range(n)], i_dc=i_dc)
    scene = duet.Scene([r.body for r in robots])
    body0 = robots[0].body
    steps_per_s = int(round(body0.substeps / units.DECISION_S))
    if steps_per_s % fps:
        raise UserError(f"fps must divide {steps_per_s} (physics steps per second), got {fps}")
    per_frame = steps_per_s // fps
    frames_total = int(round(seconds / units.DECISION_S))
    try:
        from PIL import ImageFont
    except ImportError:
        raise SetupError("a duet's film needs Pillow (with imageio): pip install 'corob[render]'") from None
    font = ImageFont.load_default(size=max(12, height // 30))
    names = [f"{chr(65 + i)} {p.name} (T0 {p.t0_s:.3f} s{', adaptive' if i in adapting else ''})"
             for i, p in enumerate(presets)]
    renderer, _ = make_renderer(scene, width, height, camera="track")
    events: list[tuple[float, int]] = []
    flashes: list[tuple[float, int, int]] = []
    u_hist: list[np.ndarray] = []
    index = {"t": -1.0, "nm": "", "value": 0.0}
    spd = units.STEPS_PER_DECISION

    def frames():
        import mujoco

        for j in range(frames_total):
            t_frame = j * units.DECISION_S
            fr = ens.frame(i_dc, 0.0)
            u_hist.append(fr.u)
            for i, tds in enumerate(fr.touchdowns):
                for t, leg in tds:
                    events.append((t, footstep_kind(leg, voice=i)))
                    flashes.append((t, i, leg))
            t_now = t_frame + units.DECISION_S
            if t_now - index["t"] >= 1.0 and t_now >= _INDEX_WINDOW_S:
                w = int(round(_INDEX_WINDOW_S / units.DECISION_S))
                u = np.concatenate(u_hist[-w:], axis=1)
                p = duet.pair_locking(u[0], u[1], t0_s=t_now - _INDEX_WINDOW_S)
                index.update(t=t_now, nm=p.nm, value=p.index)
            shown = scene.qpos_steps(fr.qpos_steps)  # every step: the lanes' drift follows each one
            for k in range(len(shown)):
                g = j * body0.substeps + k
                if g % per_frame:
                    continue
                t_show = g * body0.timestep_s
                scene.data.qpos[:] = shown[k]
                mujoco.mj_forward(scene.model, scene.data)
                renderer.update_scene(scene.data, camera="track")
                scn = renderer.scene
                for t, i, leg in flashes:
                    if t_show - FLASH_S <= t <= t_show:
                        add_flash(scn, scene.data.geom_xpos[scene.foot_geom_ids[4 * i + leg]],
                                  _LEG_RGB[leg] * (1.0 if i % 2 == 0 else 0.6), t_show - t)
                img = renderer.render()
                on = t_show >= couple_at_s
                lines = [(x, (255, 255, 255, 255)) for x in names]
                lines.append((f"t = {t_show:4.1f} s   " + ("hearing each other's footsteps" if on else
                                                            f"deaf to each other until {couple_at_s:g} s"),
                              (140, 255, 140, 255) if on else (255, 170, 120, 255)))
                lines.append((f"n:m {index['nm'] or '-'}   index A-B over the last {_INDEX_WINDOW_S:g} s: "
                              f"{index['value']:.2f}" if index["t"] > 0 else "n:m index: (after 6 s)",
                              (255, 235, 120, 255)))
                yield _caption(img, lines, font)
            flashes[:] = [f for f in flashes if f[0] >= t_frame - FLASH_S]

    with tempfile.TemporaryDirectory(dir=out.parent, prefix=f".{out.stem}-") as tmp:
        silent = Path(tmp) / "video.mp4"
        wav = Path(tmp) / "sound.wav"
        try:
            write_frames(frames(), silent, fps)
        finally:
            renderer.close()
        write_wav(wav, mix(events, frames_total * units.DECISION_S))
        final = Path(tmp) / "final.mp4"
        mux_audio(silent, wav, final)
        os.replace(final, out)
    u = np.concatenate(u_hist, axis=1)
    k0 = int(round(couple_at_s / units.DECISION_S)) * spd
    before = duet.scores(u[:, k0 // 2:k0], start_fraction=0.0) if k0 >= units.s_to_steps(4.0) else None
    after = duet.scores(u[:, k0:], start_fraction=0.5)
    summary = {"nm_before": before.nm if before else "", "nm_index_before": before.nm_index if before else 0.0,
               "nm_after": after.nm, "nm_index_after": after.nm_index, "plv_after": after.plv,
               "periods_after_s": list(after.periods_s), "footsteps": len(events), "adaptive": list(adapting)}
    return out, summary
