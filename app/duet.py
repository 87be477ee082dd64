"""``corob duet``: robots that hear each other's footsteps fall into step, in a window or headless.

Two (``--robots N``: more) champions side by side; every foot touchdown of one is an impulse for
the others' filters (:mod:`corob.sim.duet`: one decision's latency, 0.1 s, plus ``--delay-ms``),
and a person can join with the usual inputs (``--input keyboard|mic|FILE|metronome:...``):
every robot hears the person and the others.  The window shows all robots (a display-only scene,
:class:`corob.sim.duet.Scene`), the between-robot n:m index and PLV, and each robot's footsteps
sound in its own voice (:func:`corob.media.sonify.footstep_kind`); Rerun records it all.

This module composes the real-time pieces of ``corob play`` rather than changing them: the
timing rule :func:`app.loop.pace`, the person's onsets through :class:`app.loop.ImpulseQueue`,
the window :class:`app.viewer.Viewer` (given the scene as its body), :class:`app.sound.SoundOut`
and the inputs of :func:`app.play.make_source`.
"""

from __future__ import annotations

import json
import os
import string
import sys
import time

import numpy as np

from corob import units
from corob.errors import UserError

from .duet_cli import DEFAULT_PRESETS, DEFAULT_RRD, MAX_ROBOTS
from .loop import DecisionLoop, close_all

__all__ = ["run", "DuetSession", "DuetError", "parse_robots", "LETTERS"]

#: Robots are named A, B, C, ... in the order of --preset.
LETTERS = string.ascii_uppercase
#: Seconds of every robot's gait the live scores look at.
SCORE_WINDOW_S = 8.0


class DuetError(UserError):
    """A user error of ``corob duet``: one line, exit status 2."""


def parse_robots(text: str, n: int, option: str) -> tuple:
    """Robot letters (``A``, ``AC``, ``A,C``) as indices 0..n-1; a one-line error naming ``option`` otherwise."""
    letters = [c for c in str(text).upper() if c not in ", "]
    valid = LETTERS[:n]
    bad = [c for c in letters if c not in valid]
    if not letters or bad:
        raise DuetError(f"{option} {text!r}: name robots by letter, {', '.join(valid)} (the order of --preset)")
    return tuple(sorted({valid.index(c) for c in letters}))


def _seeds(seed: int, n: int) -> list[int]:
    return [int(seed) + 7 * i for i in range(n)]


class DuetSession(DecisionLoop):
    """An :class:`corob.sim.duet.Ensemble` against the wall clock (``realtime``) or as fast as possible.

    Each decision: the person's onsets (``source``) become impulses every robot hears, at their
    CPG steps (:class:`app.loop.ImpulseQueue`), the ensemble runs its decision, the footsteps
    go to the speaker in each robot's voice, and the sinks (window, Rerun) get a
    :class:`app.session.FrameRecord` for the scene with the ensemble's frame as ``rec.ensemble``.
    Live scores (``nm``, ``nm_index``, ``plv`` between the robots over the last
    :data:`SCORE_WINDOW_S` s) every ``score_every`` decisions, on a worker thread in real time.
    """

    def __init__(self, ensemble, scene, source=None, *, seeds, sinks=(), realtime: bool = False,
                 duration_s: float | None = 40.0, controls=None, sound=None, beat_sound: bool = True,
                 record_sound: bool = False, score_every: int = 5, stop_when=None, lock=None, keep_s: float = 1200.0):
        self._init_loop(source=source, sinks=sinks, realtime=realtime, duration_s=duration_s, controls=controls,
                        sound=sound, beat_sound=beat_sound, record_sound=record_sound, score_every=score_every,
                        stop_when=stop_when, lock=lock)
        self.ensemble = ensemble
        self.scene = scene
        self.seeds = list(seeds)
        self.person_onsets: list[float] = []
        self._u: list[np.ndarray] = []  # per decision (n, 12, 4, 3)
        self._keep = int(round(keep_s / units.DECISION_S))
        self.resets = 0

    @property
    def u(self) -> np.ndarray:
        """Every robot's CPG states so far, (n, steps, 4, 3)."""
        if not self._u:
            return np.zeros((self.ensemble.n, 0, 4, 3))
        return np.concatenate(self._u, axis=1)

    def _reset_in_place(self, announce: bool = True) -> None:
        c = self.controls
        with self._held():
            self.ensemble.reset(self.seeds, i_dc=c.i_dc, theta_c=c.theta_c)
        self.scene.reset_drift()
        self._u = []
        if announce:
            self.event("reset")

    def _decision(self, t_frame: float, behind: float) -> None:
        from corob.media.sonify import BEAT, footstep_kind

        c0 = time.perf_counter()
        used = self._take_impulses()
        self.person_onsets.extend(used)
        c = self.controls
        with self._held():
            fr = self.ensemble.frame(c.i_dc, c.theta_c, self._stim if used else None)
        steps = [(t, footstep_kind(leg, voice=i)) for i, tds in enumerate(fr.touchdowns) for t, leg in tds]
        beats = [(float(t), BEAT) for t in used]
        sounds = steps + (beats if self.beat_sound else [])
        if self.sound is not None and sounds:
            self.sound.play(sounds)
        if self.record_sound:
            self.sound_events.extend(beats + steps)
        self._u.append(fr.u.copy())
        if len(self._u) > self._keep:
            del self._u[0]
        if self.frame % self.score_every == self.score_every - 1:
            self._score()
        compute = time.perf_counter() - c0
        self.compute_times.append(compute)
        if self.sinks:
            self.sinks_frame(fr, used, t_frame, compute, behind)
        if not fr.upright.all():
            bad = ", ".join(LETTERS[i] for i in np.flatnonzero(~fr.upright))
            self.event(f"robot {bad}: simulation unstable; resetting", "ERROR")
            self._reset_in_place(announce=False)
            self.resets += 1
        self.frame += 1

    def sinks_frame(self, fr, used, t_frame: float, compute: float, behind: float) -> None:
        """Hand one decision to the sinks, as a FrameRecord of the scene (the window's and Rerun's)."""
        from .session import FrameRecord

        n = self.ensemble.n
        spd = units.STEPS_PER_DECISION
        u = np.zeros((spd, 4, 3))
        k = min(n, 4)
        u[:, :k, :] = fr.u[:k, :, 0, :].transpose(1, 0, 2)  # the figure's four lines: each robot's LH neurons
        qsteps = None
        if fr.qpos_steps is not None:
            qsteps = self.scene.qpos_steps(fr.qpos_steps)
        self.scene.set([r.body.data.qpos for r in self.ensemble.robots])
        rec = FrameRecord(frame=self.frame, t_s=t_frame, stim=fr.stim.max(axis=0), lowpass=np.zeros(spd), u=u,
                          filter_u=None, targets_rad=np.zeros((3, 4)), joints_rad=np.zeros((3, 4)),
                          contacts=np.zeros(4, dtype=bool), compute_s=compute, behind_s=behind,
                          controls={"i_dc": self.controls.i_dc, "theta_c": self.controls.theta_c,
                                    "stimulus_on": self.controls.stimulus_on},
                          onsets=tuple(used), qpos_steps=qsteps,
                          touchdowns=tuple((t, 4 * i + leg) for i, tds in enumerate(fr.touchdowns) for t, leg in tds))
        rec.ensemble = fr
        for s in self.sinks:
            s.frame(rec, self.scores, self.scene)

    def _score(self) -> None:
        keep = int(round(SCORE_WINDOW_S / units.DECISION_S))
        u = np.concatenate(self._u[-keep:], axis=1)
        self._score_async(live_scores, u, units.DECISION_S * (self.frame + 1 - len(self._u[-keep:])))


def live_scores(u: np.ndarray, t0_s: float) -> dict:
    """The window's and Rerun's numbers from the last seconds of every robot's gait (n, steps, 4, 3)."""
    from corob.sim import duet

    out = {"nm": "", "nm_index": 0.0, "plv": 0.0, "sync": 0.0, "periods_s": [0.0] * u.shape[0], "gait_period_s": 0.0}
    if u.shape[1] < units.s_to_steps(3.0):
        return out
    s = duet.scores(u, start_fraction=0.0)
    # "sync" is what the window's third figure plots first: here the robots' n:m index.
    out.update(nm=s.nm, nm_index=s.nm_index, plv=s.plv, sync=s.nm_index, periods_s=list(s.periods_s),
               gait_period_s=s.periods_s[0])
    return out


def _texts(names):
    def texts(rec, scores):
        per = scores.get("periods_s") or []
        left = ["n:m", "n:m index", "PLV"] + [f"{LETTERS[i]} period" for i in range(len(names))] + ["timing"]
        right = [scores.get("nm") or "-", f"{scores.get('nm_index', 0.0):.2f}", f"{scores.get('plv', 0.0):.2f}"]
        right += [f"{per[i]:.3f} s" if i < len(per) and per[i] else "-" for i in range(len(names))]
        right.append("BEHIND REAL TIME by %.0f ms" % (rec.behind_s * 1000) if rec.behind_s > 0.05 else "on time")
        return "\n".join(left), "\n".join(right)

    return texts


def _presets(args):
    from corob import presets

    names = list(args.preset or DEFAULT_PRESETS)
    n = args.robots or max(2, len(names))
    if len(names) > n:
        raise DuetError(f"--robots {n} but {len(names)} presets given; give at most {n} --preset")
    if n > MAX_ROBOTS:
        raise DuetError(f"--robots must be at most {MAX_ROBOTS}")
    loaded = {}
    for name in names:
        if name not in loaded:
            try:
                loaded[name] = presets.load(name)
            except presets.PresetError as e:
                raise DuetError(str(e)) from None
    chosen = [loaded[names[i % len(names)]] for i in range(n)]
    if len(chosen) >= 2 and len({p.body for p in chosen}) > 1:
        pass  # different bodies are fine: each robot has its own model
    return chosen


def _coupling(args, n):
    from corob.sim import duet

    deaf = parse_robots(args.deaf, n, "--deaf") if args.deaf else ()
    return duet.Coupling(strength=float(args.coupling), delay_s=float(args.delay_ms) / 1000.0,
                         topology=args.topology, feet=args.feet, deaf=deaf, coupled=not args.uncoupled,
                         refractory_s=float(args.refractory_ms) / 1000.0)


def _adaptive(args, n):
    a = str(args.adaptive).strip().lower()
    if a in ("auto", "none", "all"):
        return a
    return parse_robots(args.adaptive, n, "--adaptive")


def reference_periods(presets_, adaptive, coupling, seeds, duration_s, i_dc, theta_c, person_onsets=()):
    """Each robot's gait period over the second half of the same run without hearing each other
    (the same seeds, the same person's onsets): what the coupling changed."""
    from corob.sim import duet

    robots, _ = duet.ensemble_robots(presets_, adaptive, coupling)
    onsets = np.sort(np.asarray(person_onsets, dtype=float))
    spd = units.STEPS_PER_DECISION

    def external(j):
        if not onsets.size:
            return None
        out = np.zeros(spd)
        k = np.floor(onsets / units.STEP_S + 1e-9).astype(int) - j * spd
        out[k[(k >= 0) & (k < spd)]] = 1.0
        return out if out.any() else None

    r = duet.run(robots, duration_s, coupling=duet.Coupling(coupled=False), seeds=seeds, i_dc=i_dc,
                 theta_c=theta_c, external=external)
    half = r.u.shape[1] // 2
    return [duet.gait_period_s(r.u[i, half:], t0_s=half * units.STEP_S) for i in range(len(robots))], r


def _film(args, chosen, coupling, adaptive) -> int:
    from corob.media import duet_video

    if args.input != "none":
        raise DuetError("--video films the robots alone; drop --input")
    duration = args.duration if args.duration is not None else 30.0
    if args.couple_at >= duration:
        raise DuetError(f"--couple-at {args.couple_at:g} must be before the end of the film (--duration {duration:g})")
    print(f"corob duet: filming {duration:g} s into {args.video} (coupled from {args.couple_at:g} s)", file=sys.stderr)
    out, summary = duet_video.record_duet(chosen, args.video, seconds=duration, couple_at_s=args.couple_at,
                                          coupling=coupling, adaptive=adaptive, seeds=_seeds(args.seed, len(chosen)),
                                          i_dc=args.i_dc, width=args.video_size[0], height=args.video_size[1])
    print(f"corob duet: wrote {out}: before coupling n:m {summary['nm_before'] or '-'} index "
          f"{summary['nm_index_before']:.2f}; coupled, second half n:m {summary['nm_after']} index "
          f"{summary['nm_index_after']:.2f}", file=sys.stderr)
    if args.json:
        print(json.dumps(summary))
    return 0


def run(args) -> int:
    if args.video is not None:
        # A film is rendered offscreen, and MuJoCo takes its GL backend from MUJOCO_GL when it is
        # first imported: choose it before anything below imports MuJoCo.
        os.environ.setdefault("MUJOCO_GL", "egl")
    from corob.media.sonify import SoundSet
    from corob.sim import duet

    from .loop import Controls
    from .play import check_window_and_sound, inner_source, make_source
    from .viewer import HELP, Viewer

    headless, sounds, wav = check_window_and_sound(args, "corob duet", DuetError, window=args.video is None)
    rrd = args.rrd or (DEFAULT_RRD if headless and not args.spawn and not args.json and args.video is None else None)
    if rrd is not None:
        from .rerun_log import check_rrd

        check_rrd(rrd)
    chosen = _presets(args)
    n = len(chosen)
    coupling = _coupling(args, n)
    adaptive = _adaptive(args, n)
    realtime = True if not headless else args.realtime
    text = args.input
    if text != "none" and not realtime and (text in ("keyboard", "midi") or text.startswith(("mic", "midi:"))):
        raise DuetError(f"--input {text} needs real time: a window, or --headless --realtime")
    if args.video is not None:
        return _film(args, chosen, coupling, adaptive)
    robots, adapting = duet.ensemble_robots(chosen, adaptive, coupling)
    ens = duet.Ensemble(robots, coupling, record_steps=not headless, couple_from_s=args.couple_at)
    scene = duet.Scene([r.body for r in robots])
    names = [p.name for p in chosen]
    source = None
    if text != "none":
        source = make_source(text, min(p.t0_s for p in chosen if p.t0_s) if any(p.t0_s for p in chosen) else None,
                         args.seed, headless=headless)
    duration = args.duration if args.duration is not None else (40.0 if headless else None)
    seeds = _seeds(args.seed, n)
    sinks = []
    logger = None
    if rrd or args.spawn:
        from .rerun_log import DuetLogger

        logger = DuetLogger(scene, names, rrd=rrd, spawn=args.spawn)
        sinks.append(logger)
    controls = Controls(i_dc=args.i_dc, theta_c=args.theta_c)
    speaker = None
    if not headless and sounds is not SoundSet.OFF:
        from .sound import SoundOut

        speaker = SoundOut(sounds)
    session = DuetSession(ens, scene, source, seeds=seeds, sinks=sinks, realtime=realtime, duration_s=duration,
                          controls=controls, sound=speaker,
                          beat_sound=bool(getattr(inner_source(source), "needs_clicks", False)),
                          record_sound=wav is not None)
    viewer = terminal = None

    def on_key(key):
        msg = controls.apply(key)
        if msg:
            session.event(msg)

    tap = getattr(source, "tap", None)
    who = ", ".join(f"{LETTERS[i]} {names[i]} (T0 {chosen[i].t0_s:.3f} s{', adaptive' if i in adapting else ''})"
                    for i in range(n))
    how = ("uncoupled" if args.uncoupled else
           f"coupling {args.coupling:g}, {args.topology}, feet {args.feet}, latency {100 + args.delay_ms:g} ms"
           + (f", deaf {args.deaf}" if args.deaf else ""))
    if not headless:
        try:
            viewer = Viewer(scene, on_tap=tap, on_key=on_key, show_ui=args.show_ui, texts=_texts(names),
                            help_text=HELP.replace(" | N next preset", ""),  # a duet has no next preset
                            title_lines=[f"corob duet: {who}", how, f"input: {source.name if source else 'none'}"],
                            figures=(("heard impulses (any robot)", ["impulse", ""]),
                                     ("each robot's LH leg neuron u_A", [LETTERS[i] for i in range(min(n, 4))]),
                                     ("between the robots: n:m index, PLV", ["n:m index", "PLV"])))
        except RuntimeError:
            if logger is not None:
                logger.discard()
            raise
        with viewer.handle.lock():
            # From in front, a little to the side: the robots side by side rather than one behind the other.
            viewer.handle.cam.azimuth = 200.0
            viewer.handle.cam.distance = 2.2 + 0.5 * n
        # No lock: the window plays back its own MjData, the robots' physics never waits for it.
        session.sinks.append(viewer)
        session.stop_when = lambda: not viewer.running
    elif args.realtime and text == "keyboard":
        from .keyboard import KeyboardInputError, TerminalTaps

        try:
            terminal = TerminalTaps(on_tap=tap, on_key=on_key)
            terminal.start()
        except KeyboardInputError as e:
            raise DuetError(str(e)) from None
    print(f"corob duet: {who}; {how}" + (f"; recording {rrd}" if rrd else ""), file=sys.stderr)
    try:
        session.run()
    except KeyboardInterrupt:
        pass
    finally:
        close_all(session, "corob duet", terminal=terminal, logger=logger, viewer=viewer, wav=wav, sounds=sounds)
    if speaker is not None:
        print(f"corob duet: sound {speaker.summary()}", file=sys.stderr)
    ct = session.compute_times
    u = session.u
    final = duet.scores(u) if u.shape[1] >= units.s_to_steps(4.0) else None
    if ct:
        print(f"corob duet: {session.frame * units.DECISION_S:.1f} s simulated, {n} robots; compute per 0.1 s frame "
              f"median {np.median(ct) * 1000:.2f} ms, 99th percentile {np.percentile(ct, 99) * 1000:.2f} ms"
              + (f"; second half n:m {final.nm or '-'} index {final.nm_index:.3f}, PLV {final.plv:.3f}" if final else ""),
              file=sys.stderr)
    if args.json:
        t_run = session.frame * units.DECISION_S
        free, _ = reference_periods(chosen, adaptive, coupling, seeds, t_run, args.i_dc, args.theta_c, session.person_onsets) \
            if t_run >= 4.0 else ([0.0] * n, None)
        out = {
            "robots": [{"name": LETTERS[i], "preset": names[i], "t0_s": chosen[i].t0_s, "adaptive": i in adapting,
                        "period_s": final.periods_s[i] if final else 0.0, "period_uncoupled_s": free[i]}
                       for i in range(n)],
            "nm": final.nm if final else "", "nm_index": final.nm_index if final else 0.0,
            "plv": final.plv if final else 0.0,
            "pairs": [{"a": LETTERS[p.a], "b": LETTERS[p.b], "nm": p.nm, "nm_index": p.index, "plv": p.plv}
                      for p in (final.pairs if final else ())],
            "periods_s": {LETTERS[i]: {"coupled": final.periods_s[i] if final else 0.0, "uncoupled": free[i]}
                          for i in range(n)},
            "coupled": not args.uncoupled, "coupling": args.coupling, "delay_ms": args.delay_ms,
            "latency_ms": 1000 * duet.LATENCY_S + args.delay_ms, "topology": args.topology, "feet": args.feet,
            "refractory_ms": args.refractory_ms,
            "deaf": [LETTERS[i] for i in coupling.deaf], "duration_s": t_run, "seeds": seeds,
            "resets": session.resets,
            "compute_ms_p99": float(np.percentile(ct, 99) * 1000) if ct else 0.0,
        }
        print(json.dumps(out))
    return 0
