"""The one module that owns Rerun: entity paths, timelines, the blueprint, the static robot.

Entity paths (timeline ``sim_time``, seconds of session time; ``frame``, the decision index):

* ``world/robot/<body>``: the pose of each MuJoCo body per decision; its geoms (boxes,
  capsules, spheres) are logged once, static, as children; ``world/floor`` static.
* ``joints/target``, ``joints/angle``: the 12 targets and angles (rad), one series per joint
  (``<limb>_<HAA|HFE|KFE>``, hip rows first).
* ``neurons/cpg`` (12 series ``<limb>_<A|B|IN>``) at every CPG step (8.33 ms), and
  ``neurons/filter`` (6 series) per decision: neuron states u.
* ``stimulus/impulse`` (0/1) and ``stimulus/filtered`` (I_f), at every CPG step.
* ``contacts`` (4 series, 0/1) per decision; ``footsteps`` (4 series): a row at each physics
  step where a foot landed, 1 for the legs that landed then, 0 for the others.

Multi-series entities are one ``Scalars`` batch a row: a frame is a handful of log calls, not
dozens, which keeps logging inside the real-time budget.
* ``sync/wavelet``, ``sync/plv``, ``sync/nm_index``, ``sync/gait_period_s``,
  ``sync/stim_period_s``, ``sync/locked`` (1 while locked to the beats): the scores, each time they
  are computed; ``sync/nm`` text, and ``sync/lock`` ("locked 1:1 after 3 beats") when it changes.
* ``status/compute_ms``, ``status/behind_ms`` per decision; ``log`` a text log of events.

Pinned rerun-sdk (``pyproject.toml``): .rrd files open only in neighbouring viewer versions.
"""

from __future__ import annotations

import numpy as np

from corob import units
from corob.errors import SetupError, UserError
from corob.sim.body import LIMBS

from .session import lock_text

__all__ = ["RerunLogger", "ENTITY_PATHS", "blueprint", "check_rrd", "DuetLogger", "duet_blueprint", "DUET_ROBOT_PATHS", "DUET_PATHS"]

_JOINTS = [f"{limb}_{j}" for j in ("HAA", "HFE", "KFE") for limb in LIMBS]  # rows hip, leg, knee
_NEURONS = [f"{limb}_{n}" for limb in LIMBS for n in ("A", "B", "IN")]
_SYNC = ("wavelet", "plv", "nm_index", "gait_period_s", "stim_period_s", "locked")

#: Every time-series entity path the logger writes, with its number of series (the tests read them back).
ENTITY_PATHS = {
    "joints/target": 12, "joints/angle": 12, "neurons/cpg": 12, "neurons/filter": 6,
    "stimulus/impulse": 1, "stimulus/filtered": 1, "contacts": 4,
    **{f"sync/{s}": 1 for s in _SYNC},
    "status/compute_ms": 1, "status/behind_ms": 1,
}


def _rr():
    try:
        import rerun as rr
    except ImportError:
        raise SetupError("Rerun logging needs rerun-sdk: pip install 'corob[app]'") from None
    return rr


def blueprint():
    """The layout for watching: the robot large on the left, stimulus and sync, neurons, joints on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="robot"),
                rrb.TextLogView(origin="log", name="events"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="stimulus", name="stimulus (impulses, filtered I_f)"),
                rrb.TimeSeriesView(origin="sync", name="sync: wavelet, PLV, n:m index, periods (s)"),
                rrb.TimeSeriesView(origin="neurons/cpg", name="CPG neurons u"),
                rrb.TimeSeriesView(origin="joints", name="joint targets and angles (rad)"),
                rrb.TimeSeriesView(origin="contacts", name="foot contacts"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
    )


class RerunLogger:
    """Log a session to an .rrd file (``rrd``), a spawned viewer (``spawn``), or both.

    A session sink: :meth:`frame` per decision, :meth:`event` for text.  ``close()`` flushes,
    writes Rerun's footer and only then moves the file into place: until then it is written under
    a temporary name beside ``rrd``, so a refused, failed or interrupted run never empties a
    recording the user had, and ``rrd`` always holds a finished file.
    """

    def __init__(self, body, *, rrd=None, spawn: bool = False, name: str = "corob", recording_id: str | None = None):
        rr = _rr()
        self.rr = rr
        self._lock_said = None  # the lock in words, last logged
        self.rec = rr.RecordingStream("corob", recording_id=recording_id)
        if rrd is None and not spawn:
            raise ValueError("RerunLogger needs rrd=PATH or spawn=True")
        self.rrd = None if rrd is None else check_rrd(rrd)
        self._tmp = None
        if spawn:
            self.rec.spawn()
        if self.rrd is not None:
            self._tmp = _temporary(self.rrd)
            # A logger never closed (a failure or Ctrl-C before the session's own cleanup) leaves no
            # half-written temporary behind: it goes when the logger does, or at exit.
            import weakref

            self._orphan = weakref.finalize(self, _remove, self._tmp)
            if spawn:
                # Tee to the file too: a second sink on the same stream.
                self.rec.set_sinks(rr.GrpcSink(), rr.FileSink(str(self._tmp)))
            else:
                self.rec.save(str(self._tmp))
        self.rec.send_blueprint(blueprint())
        self.rec.log("log", rr.TextLog(f"session {name} started"), static=False)
        self._static(body)
        self._t_step = None
        # Per-CPG-step columns are sent every few decisions, not every one: each send_columns call
        # keeps ~1.6 kB inside rerun-sdk 0.41 for good (about 200 MB an hour at one call per entity
        # and decision; benchmarks/memory.py); batches of 50 (5 s) keep an hour's growth to a few MB.
        # A spawned viewer gets them every 0.5 s; for a file only the finished recording matters.
        self.columns_every = 5 if spawn else 50
        self._cols: list = []

    # -- static ---------------------------------------------------------------------------
    def _static(self, body) -> None:
        import mujoco

        rr, rec = self.rr, self.rec
        m = body.model
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log("world/floor", rr.Boxes3D(half_sizes=[[3.0, 3.0, 0.001]], centers=[[0, 0, -0.001]],
                                          colors=[[40, 60, 80]], fill_mode="solid"), static=True)
        self._bodies = []
        for b in range(1, m.nbody):
            name = m.body(b).name
            self._bodies.append((b, f"world/robot/{name}"))
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == 0:
                continue
            path = f"world/robot/{m.body(b).name}/{m.geom(g).name or f'geom{g}'}"
            t = int(m.geom_type[g])
            size = m.geom_size[g]
            pos = m.geom_pos[g]
            q = m.geom_quat[g]  # w, x, y, z
            xyzw = [q[1], q[2], q[3], q[0]]
            rgba = (np.clip(m.geom_rgba[g], 0, 1) * 255).astype(np.uint8)
            if m.geom_matid[g] >= 0:
                rgba = (np.clip(m.mat_rgba[m.geom_matid[g]], 0, 1) * 255).astype(np.uint8)
            if t == mujoco.mjtGeom.mjGEOM_BOX:
                arch = rr.Boxes3D(half_sizes=[size], centers=[pos], quaternions=[xyzw], colors=[rgba],
                                  fill_mode="solid")
            elif t == mujoco.mjtGeom.mjGEOM_CAPSULE:
                # Rerun's capsule runs from its translation along +z for `length`; MuJoCo's is centred.
                rot = np.empty(9)
                mujoco.mju_quat2Mat(rot, q)
                start = pos - rot.reshape(3, 3)[:, 2] * size[1]
                arch = rr.Capsules3D(lengths=[2 * size[1]], radii=[size[0]], translations=[start],
                                     quaternions=[xyzw], colors=[rgba])
            elif t == mujoco.mjtGeom.mjGEOM_SPHERE:
                arch = rr.Ellipsoids3D(half_sizes=[[size[0]] * 3], centers=[pos], colors=[rgba], fill_mode="solid")
            else:
                continue
            rec.log(path, arch, static=True)
        for series, names in (("joints/target", _JOINTS), ("joints/angle", _JOINTS), ("neurons/cpg", _NEURONS),
                              ("neurons/filter", [f"filter {i}" for i in range(6)]), ("contacts", list(LIMBS))):
            rec.log(series, rr.SeriesLines(names=names), static=True)
        rec.log("stimulus/impulse", rr.SeriesPoints(names="impulse", markers="circle"), static=True)
        rec.log("stimulus/filtered", rr.SeriesLines(names="I_f"), static=True)
        rec.log("footsteps", rr.SeriesPoints(names=list(LIMBS), markers="diamond"), static=True)

    # -- per decision ---------------------------------------------------------------------
    def frame(self, rec_, scores: dict, body) -> None:
        rr, rec = self.rr, self.rec
        spd = units.STEPS_PER_DECISION
        t_end = rec_.t_s + units.DECISION_S
        rec.set_time("frame", sequence=rec_.frame)
        rec.set_time("sim_time", duration=t_end)
        d = body.data
        for b, path in self._bodies:
            q = d.xquat[b]
            rec.log(path, rr.Transform3D(translation=d.xpos[b], quaternion=[q[1], q[2], q[3], q[0]]))
        rec.log("joints/target", rr.Scalars(rec_.targets_rad.ravel()))
        rec.log("joints/angle", rr.Scalars(rec_.joints_rad.ravel()))
        rec.log("contacts", rr.Scalars(rec_.contacts.astype(float)))
        rec.log("neurons/filter", rr.Scalars(rec_.filter_u if rec_.filter_u is not None else np.zeros(6)))
        rec.log("status/compute_ms", rr.Scalars(rec_.compute_s * 1000))
        rec.log("status/behind_ms", rr.Scalars(rec_.behind_s * 1000))
        if scores and rec_.frame % 5 == 4:
            for k in _SYNC:
                v = scores.get("sync" if k == "wavelet" else k, 0.0)
                rec.log(f"sync/{k}", rr.Scalars(float(v)))
            if scores.get("nm"):
                rec.log("sync/nm", rr.TextLog(f"n:m {scores['nm']} (index {scores['nm_index']:.2f})"))
            lock = lock_text(scores)
            if lock != self._lock_said:  # the lock in words, each time it changes
                rec.log("sync/lock", rr.TextLog(lock))
                self._lock_said = lock
        # Per CPG step: columns, one call per entity for a batch of decisions (see columns_every).
        times_td, rows = [], np.zeros((0, 4))
        if rec_.touchdowns:
            # At the physics step each foot landed (5 ms): one row of 4 per landing time, 1 for
            # each leg that landed then (two feet of a trot often land in the same step), else 0.
            times_td = sorted({t for t, _ in rec_.touchdowns})
            rows = np.zeros((len(times_td), 4))
            for t, g in rec_.touchdowns:
                rows[times_td.index(t), g] = 1.0
        self._cols.append((rec_.t_s + units.STEP_S * np.arange(1, spd + 1), rec_.u.reshape(spd, 12).copy(),
                           np.array(rec_.stim, dtype=float), np.array(rec_.lowpass, dtype=float), times_td, rows))
        if len(self._cols) >= self.columns_every:
            self._send_columns()

    def _send_columns(self) -> None:
        """Send the buffered per-CPG-step columns (and footsteps), one call per entity."""
        cols, self._cols = self._cols, []
        if not cols:
            return
        rr, rec = self.rr, self.rec
        spd = units.STEPS_PER_DECISION
        times = rr.TimeColumn("sim_time", duration=np.concatenate([c[0] for c in cols]))
        u = np.concatenate([c[1] for c in cols])
        rec.send_columns("neurons/cpg", indexes=[times],
                         columns=rr.Scalars.columns(scalars=u.ravel()).partition([12] * (spd * len(cols))))
        rec.send_columns("stimulus/impulse", indexes=[times],
                         columns=rr.Scalars.columns(scalars=np.concatenate([c[2] for c in cols])))
        rec.send_columns("stimulus/filtered", indexes=[times],
                         columns=rr.Scalars.columns(scalars=np.concatenate([c[3] for c in cols])))
        t_td = [t for c in cols for t in c[4]]
        if t_td:
            rows = np.concatenate([c[5] for c in cols])
            rec.send_columns("footsteps", indexes=[rr.TimeColumn("sim_time", duration=np.array(t_td))],
                             columns=rr.Scalars.columns(scalars=rows.ravel()).partition([4] * len(t_td)))

    def event(self, text: str, level: str = "INFO") -> None:
        self.rec.log("log", self.rr.TextLog(text, level=level))

    def close(self) -> None:
        """Flush, write the footer, move the finished file to ``rrd``; safe to call twice."""
        import os

        self._send_columns()
        self.rec.flush()
        try:
            self.rec.disconnect()
        except Exception:  # pragma: no cover - best effort on an already closed sink
            pass
        tmp, self._tmp = self._tmp, None
        if getattr(self, "_orphan", None) is not None:
            self._orphan.detach()
        if tmp is not None and tmp.exists():
            os.replace(tmp, self.rrd)

    def discard(self) -> None:
        """Close without keeping anything: the temporary file goes, ``rrd`` is untouched."""
        tmp, self._tmp = self._tmp, None
        if getattr(self, "_orphan", None) is not None:
            self._orphan.detach()
        try:
            self.rec.disconnect()
        except Exception:  # pragma: no cover - best effort
            pass
        if tmp is not None and tmp.exists():
            tmp.unlink()


def check_rrd(rrd):
    """``rrd`` as a Path if a recording can be written there, else a one-line ValueError (``--rrd``)."""
    import os
    from pathlib import Path

    p = Path(rrd)
    if p.suffix != ".rrd":
        raise UserError(f"--rrd must be a file name ending in .rrd, got {str(rrd)!r}")
    if p.is_dir():
        raise UserError(f"--rrd {str(rrd)!r} is a folder; give a file name ending in .rrd")
    if not p.parent.is_dir():
        raise UserError(f"--rrd {str(rrd)!r}: the folder {str(p.parent)!r} does not exist; create it first")
    if not os.access(p.parent, os.W_OK):
        raise UserError(f"--rrd {str(rrd)!r}: the folder {str(p.parent)!r} is not writable")
    return p


def _remove(path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


def _temporary(path):
    """A fresh hidden name beside ``path`` (same folder, so the final move is atomic)."""
    import os
    import tempfile
    from pathlib import Path

    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}-", suffix=".rrd.part", dir=path.parent)
    os.close(fd)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(tmp, 0o666 & ~mask)
    return Path(tmp)


# --------------------------------------------------------------------------------------
# Several robots that hear each other (``corob duet``, :mod:`corob.sim.duet`)

#: The duet's time-series entities per robot letter X (``robots/X/...``) and between the robots (``duet/...``).
DUET_ROBOT_PATHS = {"neurons/cpg": 12, "stimulus/impulse": 1, "footsteps": 1}
DUET_PATHS = {"duet/nm_index": 1, "duet/plv": 1, "duet/period_s": None, "status/compute_ms": 1, "status/behind_ms": 1}


def duet_blueprint(letters):
    """The duet's layout: the robots large on the left; between-robot measures, heard impulses, neurons on the right."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="robots"),
                rrb.TextLogView(origin="log", name="events"),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="duet", name="between the robots: n:m index, PLV, periods (s)"),
                *[rrb.TimeSeriesView(origin=f"robots/{x}", name=f"robot {x}: heard impulses, footsteps, CPG")
                  for x in letters],
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(state="collapsed"),
    )


class DuetLogger(RerunLogger):
    """A :class:`RerunLogger` for an ensemble: the scene (every robot, ``world/robot/r<i>/...``) once,
    static, its poses per decision; per robot letter X ``robots/X/neurons/cpg`` (12 series, every CPG
    step), ``robots/X/stimulus/impulse`` (what its filter heard, every CPG step) and
    ``robots/X/footsteps`` (each landing at its physics step, valued by its leg); between the robots
    ``duet/nm_index``, ``duet/plv``, ``duet/period_s`` (one series per robot) and ``duet/nm`` text,
    each time they are scored.  The session's records carry the ensemble frame as ``rec.ensemble``."""

    def __init__(self, scene, names, *, rrd=None, spawn: bool = False, recording_id: str | None = None):
        self.letters = [chr(ord("A") + i) for i in range(len(names))]
        self.names = list(names)
        super().__init__(scene, rrd=rrd, spawn=spawn, name="duet " + " + ".join(self.names), recording_id=recording_id)
        self.rec.send_blueprint(duet_blueprint(self.letters))

    def _static(self, body) -> None:
        super()._static(body)
        rr, rec = self.rr, self.rec
        for x in self.letters:
            rec.log(f"robots/{x}/neurons/cpg", rr.SeriesLines(names=[f"{x} {n}" for n in _NEURONS]), static=True)
            rec.log(f"robots/{x}/stimulus/impulse", rr.SeriesPoints(names=f"{x} heard", markers="circle"), static=True)
            rec.log(f"robots/{x}/footsteps", rr.SeriesPoints(names=f"{x} leg (0 LH, 1 RH, 2 LF, 3 RF)",
                                                             markers="diamond"), static=True)
        rec.log("duet/period_s", rr.SeriesLines(names=[f"{x} period (s)" for x in self.letters]), static=True)

    def frame(self, rec_, scores: dict, body) -> None:
        rr, rec = self.rr, self.rec
        spd = units.STEPS_PER_DECISION
        rec.set_time("frame", sequence=rec_.frame)
        rec.set_time("sim_time", duration=rec_.t_s + units.DECISION_S)
        d = body.data
        for b, path in self._bodies:
            q = d.xquat[b]
            rec.log(path, rr.Transform3D(translation=d.xpos[b], quaternion=[q[1], q[2], q[3], q[0]]))
        rec.log("status/compute_ms", rr.Scalars(rec_.compute_s * 1000))
        rec.log("status/behind_ms", rr.Scalars(rec_.behind_s * 1000))
        if scores and rec_.frame % 5 == 4:
            rec.log("duet/nm_index", rr.Scalars(float(scores.get("nm_index", 0.0))))
            rec.log("duet/plv", rr.Scalars(float(scores.get("plv", 0.0))))
            per = list(scores.get("periods_s") or [0.0] * len(self.letters))
            rec.log("duet/period_s", rr.Scalars(np.asarray(per, dtype=float)))
            if scores.get("nm"):
                rec.log("duet/nm", rr.TextLog(f"n:m {scores['nm']} (index {scores['nm_index']:.2f})"))
        fr = rec_.ensemble
        times = rr.TimeColumn("sim_time", duration=rec_.t_s + units.STEP_S * np.arange(1, spd + 1))
        for i, x in enumerate(self.letters):
            rec.send_columns(f"robots/{x}/neurons/cpg", indexes=[times],
                             columns=rr.Scalars.columns(scalars=fr.u[i].reshape(spd, 12).ravel()).partition([12] * spd))
            rec.send_columns(f"robots/{x}/stimulus/impulse", indexes=[times],
                             columns=rr.Scalars.columns(scalars=fr.stim[i]))
            if fr.touchdowns[i]:
                t_td = np.array([t for t, _ in fr.touchdowns[i]])
                legs = np.array([float(g) for _, g in fr.touchdowns[i]])
                rec.send_columns(f"robots/{x}/footsteps", indexes=[rr.TimeColumn("sim_time", duration=t_td)],
                                 columns=rr.Scalars.columns(scalars=legs))
