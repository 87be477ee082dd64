"""The 12-neuron quadruped CPG, optionally driven through the 6-neuron filter (docs/model.md §1-3).

Forward Euler with dt = 0.16 CPG units, exactly the step of docs/model.md §1.2: every neuron is
updated from the same pre-step state; the inter-limb term reaches only interneurons; the
per-neuron inputs (tilt feedback into A and B, the filter output into IN) and the drive
d * I_DC are added last.  With a filter (docs/model.md §3.2) the low-pass and the filter step come
first, and the filter's *new* output enters the interneurons in the same step.

Limb order 0=LH, 1=RH, 2=LF, 3=RF; neuron order 0=A (leg), 1=B (knee), 2=IN.

Two layers:

* :class:`CPG` -- one network with its genome: seeded initial states, ``advance`` and
  ``record`` on immutable :class:`CPGState` values.
* :func:`run_batch` -- a population of networks with different genomes stepped by one
  compiled kernel, vectorised across the population (the evolution engine's path).

And for the robot, :class:`Controller` -- the CPG side of one 0.1 s decision: the body's tilt,
the drive, theta_C and the decision's impulses in; the leg and knee targets and the per-step
traces (u, the filter output, the low-pass) out (docs/model.md §2.2-2.4).

All run one compiled kernel (``_run``), which works in place on a network-innermost layout,
u of shape (12, B), so that LLVM vectorises across networks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from corob import units
from corob.model.filter import FILTER_PACK_SIZE, N_FILTER, as_filter_genome, initial_filter_state, pack_filter
from corob.model.genome import (FILTER_A, FILTER_B, FILTER_GAMMA, FILTER_KAPPA, FILTER_THRESHOLD, FILTER_U0,
                          IMPULSE_HEIGHT, CPGGenome, CPGParams, GenomeError)
from corob.model.neuron import du_dtau, dv_dtau, fma, relu

__all__ = [
    "N_LIMBS",
    "N_NEURONS",
    "CPG_PACK_SIZE",
    "CPGState",
    "CPG",
    "pack_cpg",
    "initial_cpg_state",
    "run_batch",
    "BatchResult",
    "Stepper",
    "Controller",
    "BURN_IN_STEPS",
]

N_LIMBS = 4
N_NEURONS = 3  # A, B, IN
#: CPG steps of burn-in before anything is measured or the body moves (docs/model.md §1.4: 8.33 s).
BURN_IN_STEPS = 1000
N_UNITS = N_LIMBS * N_NEURONS

# Packed layout of one CPG for the kernels:
#   0 b, 1 gamma, 2 u0, 3 kappa, 4 a, 5..7 bias, 8..10 drive, 11..19 W row-major, 20..35 adj row-major.
CPG_PACK_SIZE = 36
_B, _GAM, _U0, _KAP, _A, _BIAS, _DRIVE, _W, _ADJ = 0, 1, 2, 3, 4, 5, 8, 11, 20

_IMPULSE = IMPULSE_HEIGHT
_DT = units.DT_CU  # numba freezes module floats into the kernels as constants
# The filter's fixed neuron parameters (docs/model.md §3), frozen into the kernel like _DT.
_FA, _FB, _FGAM, _FKAP, _FU0, _FTH = FILTER_A, FILTER_B, FILTER_GAMMA, FILTER_KAPPA, FILTER_U0, FILTER_THRESHOLD


def pack_cpg(params: CPGParams) -> np.ndarray:
    """Pack decoded CPG parameters into the kernel's flat vector, shape (36,)."""
    out = np.empty(CPG_PACK_SIZE)
    out[_B] = params.b
    out[_GAM] = params.gamma
    out[_U0] = params.u0
    out[_KAP] = params.kappa
    out[_A] = params.a
    out[_BIAS:_DRIVE] = params.bias
    out[_DRIVE:_W] = params.drive
    out[_W:_ADJ] = params.intra.ravel()
    out[_ADJ:] = params.inter.ravel()
    return out


def initial_cpg_state(seed) -> tuple[np.ndarray, np.ndarray]:
    """The seeded CPG state of docs/model.md §1.4 / 11.3: for limbs 0..3 in turn u = -rng.random(3), v = 0.

    Returns (u, v), each shape (4, 3).
    """
    rng = np.random.default_rng(seed)
    u = np.stack([-rng.random(N_NEURONS) for _ in range(N_LIMBS)])
    return u, np.zeros((N_LIMBS, N_NEURONS))


# --------------------------------------------------------------------------------------
# Compiled kernels.  No fast-math flag at all: the multiply-adds that make population steps
# 1.4x faster are written as explicit fma (corob.model.neuron.fma), so LLVM has no choice that
# depends on the target CPU (docs/model.md §13), and nothing assumes away NaN or inf (a
# diverging network must show up).  Layout: u, v (12, B) with row 3*limb + neuron; cp (36, B); fp (69, B);
# fu, fv (6, B); lp (B,); i_dc, stim (steps, B); fb (steps, 8, B) with row 4*neuron + limb
# (neuron 0 = A, 1 = B); traces (steps, 12, B) and (steps, 4, B), or zero-length when off.


@njit(inline="always", cache=True, error_model="numpy")
def _update(uu, vv, h0, h1, h2, a, kap, u0, bias, w0, w1, w2, bgain, gam, drive, coup, z, i_dc, dt):
    """One neuron's Euler step (docs/model.md §1.2) from pre-step values; returns (u, v).

    ``h0..h2``: pre-step h(u) of the limb's A, B, IN; ``coup``: inter-limb input (0 for A, B);
    ``z``: the per-neuron input (feedback or filter output).  Scalars only, so that inlining
    adds no array reference counting to the hot loop.
    """
    du = du_dtau(uu, vv, a, kap, u0, bias)
    du += fma(w2, h2, fma(w1, h1, w0 * h0))
    un = fma(dt, du, uu)
    vn = fma(dt, dv_dtau(uu, vv, bgain, gam), vv)
    un = fma(dt, coup, un)
    un = fma(dt, fma(drive, i_dc, z), un)
    return un, vn


@njit(cache=True, error_model="numpy")
def _flush_subnormal(v, fv):
    """Zero the v of neurons silent so long that v decayed below 1e-290.

    A silent neuron's v decays geometrically into subnormals after ~1e5 steps (20 min of
    play), where every multiply takes a microcode assist (2x slower steps, measured); the
    kernel calls this every 1024 steps and at the end of each call.
    """
    for r in range(v.shape[0]):
        for b in range(v.shape[1]):
            if abs(v[r, b]) < 1e-290:
                v[r, b] = 0.0
    for r in range(fv.shape[0]):
        for b in range(fv.shape[1]):
            if abs(fv[r, b]) < 1e-290:
                fv[r, b] = 0.0


@njit(inline="always", cache=True, error_model="numpy")
def _dot6(m0, m1, m2, m3, m4, m5, x0, x1, x2, x3, x4, x5):
    # Pairs summed as a tree: a chain of six fmas is the one-network step's critical path.
    return (fma(m1, x1, m0 * x0) + fma(m3, x3, m2 * x2)) + fma(m5, x5, m4 * x4)


@njit(inline="always", cache=True, error_model="numpy")
def _dot4(m0, m1, m2, m3, x0, x1, x2, x3):
    return fma(m1, x1, m0 * x0) + fma(m3, x3, m2 * x2)


@njit(cache=True, error_model="numpy")
def _run(steps, u, v, cp, fu, fv, lp, fp, has_filter, coupled, i_dc, stim, fb, use_fb, tr_u, tr_out, record,
         cpg_dt=_DT, tr_lp=None):
    """``steps`` Euler steps of B networks in place (docs/model.md §1.2, and 3.2 with ``has_filter``).

    One network runs network-major (a tight scalar loop, the body loop's case); several run
    neuron-major with the network index innermost, which LLVM vectorises across networks.  ``coupled=False``
    steps the filter without feeding the CPG (the reference's embodied burn-in, docs/model.md §11.1 item 5).
    ``cpg_dt``: the CPG's Euler step in CPG units, dt / c for a time scale c on all of its tau and T
    (corob's adaptive mode, :mod:`corob.model.adaptive`); the filter always steps by dt.  ``tr_lp``
    (steps, B), if given with ``record``, receives the low-pass I_f after each step.
    """
    nb = u.shape[1]
    dt = _DT
    hu = np.empty((12, nb))
    fh = np.empty((6, nb))
    z_in = np.zeros((4, nb))
    single = nb == 1
    drive = np.empty(nb)  # this step's I_DC per network: i_dc and stim may be shared, shape (steps, 1)
    pulse = np.empty(nb)
    shared_dc = i_dc.shape[1] == 1
    shared_stim = stim.shape[1] == 1
    for n in range(steps):
        if shared_dc:
            x = i_dc[n, 0]
            for b in range(nb):
                drive[b] = x
        else:
            for b in range(nb):
                drive[b] = i_dc[n, b]
        if has_filter:
            if shared_stim:
                x = stim[n, 0]
                for b in range(nb):
                    pulse[b] = x
            else:
                for b in range(nb):
                    pulse[b] = stim[n, b]
            for b in range(nb):
                lp[b] = fma(lp[b], fp[1, b], (_IMPULSE * fp[0, b]) * pulse[b])
            for j in range(6):
                for b in range(nb):
                    fh[j, b] = relu(fu[j, b])
            for j in range(6):
                w = 9 + 6 * j
                for b in range(nb):
                    coup = _dot6(fp[w, b], fp[w + 1, b], fp[w + 2, b], fp[w + 3, b], fp[w + 4, b], fp[w + 5, b],
                                 fh[0, b], fh[1, b], fh[2, b], fh[3, b], fh[4, b], fh[5, b])
                    fu[j, b], fv[j, b] = _update(fu[j, b], fv[j, b], 0.0, 0.0, 0.0, _FA, _FKAP, _FU0, fp[2, b],
                                                 0.0, 0.0, 0.0, _FB, _FGAM, 0.0, coup, fp[3 + j, b] * lp[b],
                                                 0.0, dt)
            if coupled:
                for i in range(4):
                    m = 45 + 6 * i
                    for b in range(nb):
                        z_in[i, b] = _dot6(fp[m, b], fp[m + 1, b], fp[m + 2, b], fp[m + 3, b], fp[m + 4, b],
                                           fp[m + 5, b], relu(fu[0, b] - _FTH), relu(fu[1, b] - _FTH),
                                           relu(fu[2, b] - _FTH), relu(fu[3, b] - _FTH), relu(fu[4, b] - _FTH),
                                           relu(fu[5, b] - _FTH))
        if single:
            b = 0
            for r in range(12):
                hu[r, b] = relu(u[r, b])
            for i in range(4):
                for k in range(3):
                    r = 3 * i + k
                    w = _W + 3 * k
                    if k == 2:
                        a = _ADJ + 4 * i
                        coup = _dot4(cp[a, b], cp[a + 1, b], cp[a + 2, b], cp[a + 3, b],
                                     hu[2, b], hu[5, b], hu[8, b], hu[11, b])
                        z = z_in[i, b]
                    else:
                        coup = 0.0
                        z = fb[n, 4 * k + i, b] if use_fb else 0.0
                    u[r, b], v[r, b] = _update(u[r, b], v[r, b], hu[3 * i, b], hu[3 * i + 1, b],
                                               hu[3 * i + 2, b], cp[_A, b], cp[_KAP, b], cp[_U0, b],
                                               cp[_BIAS + k, b], cp[w, b], cp[w + 1, b], cp[w + 2, b],
                                               cp[_B, b], cp[_GAM, b], cp[_DRIVE + k, b], coup, z,
                                               drive[b], cpg_dt)
        else:
            for r in range(12):
                for b in range(nb):
                    hu[r, b] = relu(u[r, b])
            for i in range(4):
                for k in range(3):
                    r = 3 * i + k
                    w = _W + 3 * k
                    a = _ADJ + 4 * i
                    # Branches hoisted out of the network loop keep its body straight-line.
                    if k == 2:
                        for b in range(nb):
                            coup = _dot4(cp[a, b], cp[a + 1, b], cp[a + 2, b], cp[a + 3, b],
                                         hu[2, b], hu[5, b], hu[8, b], hu[11, b])
                            un, vn = _update(u[r, b], v[r, b], hu[3 * i, b], hu[3 * i + 1, b], hu[3 * i + 2, b],
                                             cp[_A, b], cp[_KAP, b], cp[_U0, b], cp[_BIAS + k, b], cp[w, b],
                                             cp[w + 1, b], cp[w + 2, b], cp[_B, b], cp[_GAM, b],
                                             cp[_DRIVE + k, b], coup, z_in[i, b], drive[b], cpg_dt)
                            u[r, b] = un
                            v[r, b] = vn
                    elif use_fb:
                        fr = 4 * k + i
                        for b in range(nb):
                            un, vn = _update(u[r, b], v[r, b], hu[3 * i, b], hu[3 * i + 1, b], hu[3 * i + 2, b],
                                             cp[_A, b], cp[_KAP, b], cp[_U0, b], cp[_BIAS + k, b], cp[w, b],
                                             cp[w + 1, b], cp[w + 2, b], cp[_B, b], cp[_GAM, b],
                                             cp[_DRIVE + k, b], 0.0, fb[n, fr, b], drive[b], cpg_dt)
                            u[r, b] = un
                            v[r, b] = vn
                    else:
                        for b in range(nb):
                            un, vn = _update(u[r, b], v[r, b], hu[3 * i, b], hu[3 * i + 1, b], hu[3 * i + 2, b],
                                             cp[_A, b], cp[_KAP, b], cp[_U0, b], cp[_BIAS + k, b], cp[w, b],
                                             cp[w + 1, b], cp[w + 2, b], cp[_B, b], cp[_GAM, b],
                                             cp[_DRIVE + k, b], 0.0, 0.0, drive[b], cpg_dt)
                            u[r, b] = un
                            v[r, b] = vn
        if (n & 1023) == 1023:
            _flush_subnormal(v, fv)
        if record:
            for r in range(12):
                for b in range(nb):
                    tr_u[n, r, b] = u[r, b]
            for i in range(4):
                for b in range(nb):
                    tr_out[n, i, b] = z_in[i, b]
            if tr_lp is not None:
                for b in range(nb):
                    tr_lp[n, b] = lp[b]
    _flush_subnormal(v, fv)


# --------------------------------------------------------------------------------------
# In-place stepping for loops that call the kernel many times (the body loop, the app).


class Stepper:
    """Mutable kernel buffers for B networks, stepped in place without per-call allocation.

    The embodied evaluation and the real-time app advance a network 12 steps at a time,
    thousands of times; this keeps their state in the kernel's layout between calls.
    Use :meth:`CPG.stepper` or build from packed arrays.  ``u``/``v`` views have shape (12, B).
    """

    def __init__(self, cp, u, v, fp=None, fu=None, fv=None, lp=None):
        self.cp = np.ascontiguousarray(cp, dtype=np.float64)
        self.u = np.ascontiguousarray(u, dtype=np.float64).copy()
        self.v = np.ascontiguousarray(v, dtype=np.float64).copy()
        nb = self.u.shape[1]
        self.has_filter = fp is not None
        self.fp = np.ascontiguousarray(fp if fp is not None else np.zeros((FILTER_PACK_SIZE, nb)))
        self.fu = np.ascontiguousarray(fu if fu is not None else np.zeros((N_FILTER, nb))).copy()
        self.fv = np.ascontiguousarray(fv if fv is not None else np.zeros((N_FILTER, nb))).copy()
        self.lp = np.ascontiguousarray(lp if lp is not None else np.zeros(nb), dtype=np.float64).copy()
        self._empty_u = np.zeros((0, 12, nb))
        self._empty_out = np.zeros((0, 4, nb))
        self._empty_fb = np.zeros((0, 8, nb))
        self._cache: dict = {}

    @property
    def size(self) -> int:
        return self.u.shape[1]

    def _buffers(self, steps):
        buf = self._cache.get(steps)
        if buf is None:
            buf = (np.empty((steps, 1)), np.zeros((steps, 1)))
            self._cache[steps] = buf
        return buf

    def step(self, steps, i_dc, stim=None, fb=None, *, coupled=True, tr_u=None, tr_out=None):
        """Advance ``steps`` steps in place.

        ``i_dc``: scalar, or array (steps, B) or (steps, 1) shared.  ``stim``: None, or
        (steps, B) or (steps, 1) impulse trains.
        ``fb``: None or (steps, 8, B) with row 4*neuron + limb.  ``tr_u`` (steps, 12, B) and
        ``tr_out`` (steps, 4, B), if given, receive u and the filter output after each step.
        """
        idc_buf, stim_buf = self._buffers(steps)
        if np.ndim(i_dc) == 0:
            idc_buf.fill(i_dc)
            idc = idc_buf
        else:
            idc = i_dc
        use_fb = fb is not None
        fbk = fb if use_fb else self._empty_fb
        record = tr_u is not None
        tu = tr_u if record else self._empty_u
        to = tr_out if tr_out is not None else (np.zeros((steps, 4, self.size)) if record else self._empty_out)
        st = stim if stim is not None else stim_buf
        _run(steps, self.u, self.v, self.cp, self.fu, self.fv, self.lp, self.fp, self.has_filter, coupled, idc, st,
             fbk, use_fb, tu, to, record)


# --------------------------------------------------------------------------------------
# One decision of the robot's controller: the CPG side of the controller-simulation seam.

#: Signs of the tilt feedback per limb, CPG order (docs/model.md §2.4): R +1 on the left, F +1 on the hind limbs.
_R = np.array([1.0, -1.0, 1.0, -1.0])
_F = np.array([1.0, 1.0, -1.0, -1.0])
_RAD_PER_UNIT = units.RAD_PER_ACTION_UNIT  # frozen into the kernel like _DT


@njit(cache=True, error_model="numpy")
def _decide(side, front, gains, u, v, cp, fu, fv, lp, fp, has_filter, idc, stim, fb, tr_u, tr_out, tr_lp, old_h,
            amp, zero, ramp, theta_c, out_rad, cpg_dt):
    """One decision's controller work: tilt feedback, 12 CPG steps, leg and knee targets (docs/model.md §2.2, 2.4).

    ``side``/``front`` the tilt observed at the decision's start; ``gains`` (2, 8) side- and
    front-tilt gains per feedback row (4 * neuron + limb); ``old_h`` (8,) h(u_A), h(u_B) at the
    previous decision's end, updated in place; ``amp``/``zero`` (2,) leg and knee amplitude and
    zero angle; ``out_rad`` (8,) receives leg targets then knee targets, rad; ``cpg_dt`` the CPG's
    Euler step (dt / c, :mod:`corob.model.adaptive`).
    """
    steps = idc.shape[0]
    for n in range(steps):
        for r in range(8):
            fb[n, r, 0] = gains[0, r] * side + gains[1, r] * front
    # One call whatever the step: with no fast-math flag, a runtime dt and the constant give the same bits.
    _run(steps, u, v, cp, fu, fv, lp, fp, has_filter, True, idc, stim, fb, True, tr_u, tr_out, True, cpg_dt, tr_lp)
    for i in range(4):
        for k in range(2):
            h = u[3 * i + k, 0]
            h = h * (h > 0.0)
            delta = old_h[4 * k + i] - h
            old_h[4 * k + i] = h
            x = 2.0 * amp[k] * delta
            s0 = 1.0 / (1.0 + math.exp(-x)) - 0.5
            cmd = 2.0 * ramp * s0 + zero[k] + (theta_c if k == 0 else 0.0)
            out_rad[4 * k + i] = cmd * _RAD_PER_UNIT


class Controller:
    """The CPG side of the robot: one 0.1 s decision from the body's tilt to its leg and knee targets.

    ``Controller(cpg)`` for a :class:`CPG` (with or without its filter); :meth:`reset` seeds and
    burns it in, then each :meth:`decide` takes the tilt observed at the decision's start, the
    drive, theta_C, the amplitude ramp and the decision's 12 impulses, runs the 12 CPG steps
    (tilt feedback into A and B, the filter into the interneurons, docs/model.md §2.4, 3.2) and
    returns the 8 targets (leg LH, RH, LF, RF, then knee), rad.  The per-step traces come out
    with it: u, the filter output and the low-pass I_f after each step.  :class:`corob.sim.robot.Robot`
    composes it with a :class:`corob.sim.body.Body`.
    """

    def __init__(self, cpg: CPG):
        self.cpg = cpg
        bp = cpg.genome.body
        self._gains = np.stack([
            np.concatenate([bp.q_a_side * _R, bp.q_b_side * _R]),
            np.concatenate([bp.q_a_front * _F, bp.q_b_front * _F]),
        ])
        self._amp = np.array([bp.leg_amp, bp.knee_amp])
        self._zero = np.array([bp.leg_zero, bp.knee_zero])
        spd = units.STEPS_PER_DECISION
        self._idc = np.empty((spd, 1))
        self._fb = np.zeros((spd, 8, 1))
        self._no_stim = np.zeros((spd, 1))
        self._stim = np.zeros((spd, 1))
        #: (12, 12, 1) u after each step of the last decision that was given no ``tr_u``
        self.u_trace = np.empty((spd, 12, 1))
        self._tr_out = np.zeros((spd, 4, 1))
        #: (12, 1) the low-pass I_f after each step of the last decision (zeros without a filter)
        self.lowpass_trace = np.zeros((spd, 1))
        self.targets_rad = np.empty(8)
        self.stepper = None

    @property
    def has_filter(self) -> bool:
        return self.cpg.filter is not None

    def reset(self, seed: int, filter_seed: int | None = None, *, burn_in_i_dc: float = 1.0,
              burn_in_steps: int = BURN_IN_STEPS) -> None:
        """Seed the state (docs/model.md §11.1 item 3) and burn it in, the filter uncoupled (§11.1 item 5)."""
        self.stepper = self.cpg.stepper(self.cpg.initial_state(seed, filter_seed))
        self.stepper.step(burn_in_steps, burn_in_i_dc, coupled=False)
        st = self.stepper
        self._old_h = np.concatenate([np.maximum(st.u[0::3, 0], 0.0), np.maximum(st.u[1::3, 0], 0.0)])
        self.lowpass_trace.fill(float(st.lp[0]))

    def decide(self, side: float, front: float, i_dc: float, theta_c: float, ramp: float, stimulus=None, *,
               cpg_dt: float = _DT, tr_u=None, tr_out=None) -> np.ndarray:
        """One decision; returns the 8 targets, rad (a buffer rewritten by the next call).

        ``stimulus``: None or the decision's 12 per-step impulse values (shape (12, 1) or (12,)).
        ``tr_u`` (12, 12, 1) and ``tr_out`` (12, 4, 1), if given, receive u and the filter output
        after each CPG step; :attr:`lowpass_trace` always receives I_f.  ``cpg_dt``: the CPG's
        Euler step (dt / c in corob's adaptive mode).
        """
        if self.stepper is None:
            raise RuntimeError("call reset(seed) before the first decision")
        st = self.stepper
        self._idc.fill(i_dc)
        if stimulus is None:
            s = self._no_stim
        else:
            s = self._stim
            s[:, 0] = np.ravel(stimulus)
        _decide(side, front, self._gains, st.u, st.v, st.cp, st.fu, st.fv, st.lp, st.fp, st.has_filter, self._idc,
                s, self._fb, self.u_trace if tr_u is None else tr_u, self._tr_out if tr_out is None else tr_out,
                self.lowpass_trace, self._old_h, self._amp, self._zero, ramp, float(theta_c), self.targets_rad,
                cpg_dt)
        return self.targets_rad

    @property
    def last_stimulus(self) -> np.ndarray:
        """The (12, 1) impulses of the last decision (zeros if it had none)."""
        return self._stim


# --------------------------------------------------------------------------------------
# One network with its genome.


@dataclass(frozen=True)
class CPGState:
    """The state of one CPG (and its filter, if any) between calls.

    ``u``, ``v``: shape (4, 3), limbs LH, RH, LF, RF, neurons A, B, IN.  With a filter,
    ``filter_u``, ``filter_v`` (shape (6,)) and ``lowpass``, the low-passed stimulus I_f
    of the last step (docs/model.md §3.3), so consecutive calls continue one another exactly.
    """

    u: np.ndarray
    v: np.ndarray
    filter_u: np.ndarray | None = None
    filter_v: np.ndarray | None = None
    lowpass: float = 0.0

    def __post_init__(self):
        for name in ("u", "v", "filter_u", "filter_v"):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, dtype=np.float64)
                a.setflags(write=False)
                object.__setattr__(self, name, a)


def _as_cpg_genome(genome) -> CPGGenome:
    if isinstance(genome, CPGGenome):
        return genome
    return CPGGenome.from_alleles(genome)


class CPG:
    """One CPG network with its genome, and optionally its input filter.

    ``CPG(genome, filter=None)``: ``genome`` is a :class:`~corob.model.genome.CPGGenome` or 32
    alleles; ``filter`` a :class:`~corob.model.genome.FilterGenome`, 62 alleles, or None.
    """

    def __init__(self, genome, filter=None):
        self.genome = _as_cpg_genome(genome)
        self.filter = None if filter is None else as_filter_genome(filter)
        self.packed = pack_cpg(self.genome.cpg)
        self.packed_filter = None if self.filter is None else pack_filter(self.filter.params)

    @property
    def params(self) -> CPGParams:
        return self.genome.cpg

    def initial_state(self, seed, filter_seed=None) -> CPGState:
        """The seeded state (docs/model.md §11.1 item 3); the filter's from ``default_rng(filter_seed)``, or ``seed + 1`` if None."""
        u, v = initial_cpg_state(seed)
        if self.filter is None:
            return CPGState(u=u, v=v)
        if filter_seed is None:
            if seed is None:
                raise ValueError("a CPG with a filter needs an integer seed (or an explicit filter_seed)")
            filter_seed = seed + 1
        fu, fv = initial_filter_state(filter_seed)
        return CPGState(u=u, v=v, filter_u=fu, filter_v=fv, lowpass=0.0)

    def stepper(self, state: CPGState) -> Stepper:
        """In-place kernel buffers holding ``state`` (for loops that step thousands of times)."""
        u = state.u.reshape(N_UNITS, 1)
        v = state.v.reshape(N_UNITS, 1)
        if self.filter is None:
            return Stepper(self.packed[:, None], u, v)
        if state.filter_u is None:
            raise ValueError("this CPG has a filter, but the state has no filter_u/filter_v: use initial_state()")
        return Stepper(self.packed[:, None], u, v, self.packed_filter[:, None], state.filter_u[:, None],
                       state.filter_v[:, None], np.array([state.lowpass]))

    @staticmethod
    def state_of(stepper: Stepper, index: int = 0) -> CPGState:
        """The :class:`CPGState` of network ``index`` of a stepper."""
        u = stepper.u[:, index].reshape(N_LIMBS, N_NEURONS)
        v = stepper.v[:, index].reshape(N_LIMBS, N_NEURONS)
        if not stepper.has_filter:
            return CPGState(u=u, v=v)
        return CPGState(u=u, v=v, filter_u=stepper.fu[:, index], filter_v=stepper.fv[:, index],
                        lowpass=float(stepper.lp[index]))

    def _inputs(self, steps, i_dc, stimulus, feedback):
        steps = _check_steps(steps)
        idc = _per_step(i_dc, steps, "i_dc")
        stim = None
        if stimulus is not None:
            if self.filter is None:
                raise ValueError("a stimulus needs a filter: build CPG(genome, filter=...) to feed impulses")
            stim = _per_step(stimulus, steps, "stimulus")
        fb = None
        if feedback is not None:
            fb = np.asarray(feedback, dtype=np.float64)
            if fb.ndim != 3 or fb.shape[1:] != (N_LIMBS, 2) or fb.shape[0] < steps:
                raise ValueError(f"feedback must have shape (steps >= {steps}, 4, 2), got {fb.shape}")
            # (steps, limb, neuron) -> (steps, 4*neuron + limb, 1)
            fb = np.ascontiguousarray(fb[:steps].transpose(0, 2, 1).reshape(steps, 8, 1))
        return steps, idc, stim, fb

    def advance(self, state: CPGState, steps: int, i_dc, stimulus=None, feedback=None) -> CPGState:
        """The state after ``steps`` Euler steps.

        ``i_dc``: scalar or per-step array (length >= steps).  ``stimulus``: per-step impulse
        train (1 where an impulse falls), needs a filter.  ``feedback``: per-step input to
        neurons A and B, shape (steps, 4, 2).  Missing inputs are zero.
        """
        steps, idc, stim, fb = self._inputs(steps, i_dc, stimulus, feedback)
        st = self.stepper(state)
        st.step(steps, idc, stim, fb)
        return self.state_of(st)

    def record(self, state: CPGState, steps: int, i_dc, stimulus=None, feedback=None):
        """``(final_state, u)`` with ``u`` shape (steps, 4, 3): ``u[k]`` is u after k + 1 steps."""
        final, u, _ = self.record_all(state, steps, i_dc, stimulus, feedback)
        return final, u

    def record_all(self, state: CPGState, steps: int, i_dc, stimulus=None, feedback=None):
        """``(final_state, u, filter_out)``: as :meth:`record`, plus the filter output per step.

        ``filter_out`` has shape (steps, 4): M h(u_f - 0.15) into each limb's interneuron
        (zeros without a filter).
        """
        steps, idc, stim, fb = self._inputs(steps, i_dc, stimulus, feedback)
        st = self.stepper(state)
        tr_u = np.empty((steps, N_UNITS, 1))
        tr_out = np.zeros((steps, N_LIMBS, 1))
        st.step(steps, idc, stim, fb, tr_u=tr_u, tr_out=tr_out)
        return self.state_of(st), tr_u[:, :, 0].reshape(steps, N_LIMBS, N_NEURONS), tr_out[:, :, 0]


def _check_steps(steps) -> int:
    if isinstance(steps, (bool, np.bool_)) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise ValueError(f"steps must be a non-negative integer, got {steps!r}")
    return int(steps)


def _per_step(x, steps: int, name: str) -> np.ndarray:
    """A scalar or per-step series as a (steps, 1) float array; shorter than steps is an error."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.full((steps, 1), float(a))
    if a.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D per-step array, got shape {a.shape}")
    if a.shape[0] < steps:
        raise ValueError(f"{name} has {a.shape[0]} steps, fewer than the {steps} requested")
    return np.ascontiguousarray(a[:steps, None])


# --------------------------------------------------------------------------------------
# A population at once.


@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_batch` returns.  Shapes: B networks, ``steps`` steps.

    ``u``, ``v``: (B, 4, 3) final states; ``filter_u``, ``filter_v``: (B, 6) or None;
    ``lowpass``: (B,) or None; ``trace``: (B, steps, 4, 3) or None (``trace[:, k]`` is u
    after k + 1 steps); ``filter_out``: (B, steps, 4) or None.
    """

    u: np.ndarray
    v: np.ndarray
    filter_u: np.ndarray | None = None
    filter_v: np.ndarray | None = None
    lowpass: np.ndarray | None = None
    trace: np.ndarray | None = field(default=None, repr=False)
    filter_out: np.ndarray | None = field(default=None, repr=False)


def _per_step_batch(x, steps, nb, name):
    """Kernel layout (steps, B), or (steps, 1) for a series all networks share."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 0:
        return np.full((steps, 1), float(a))
    if a.ndim == 1:
        if a.shape[0] < steps:
            raise ValueError(f"{name} has {a.shape[0]} steps, fewer than the {steps} requested")
        return np.ascontiguousarray(a[:steps, None])
    if a.ndim == 2 and a.shape[0] == nb:
        if a.shape[1] < steps:
            raise ValueError(f"{name} has {a.shape[1]} steps, fewer than the {steps} requested")
        return np.ascontiguousarray(a[:, :steps].T)
    raise ValueError(f"{name} must be a scalar, (steps,) or (B={nb}, steps), got shape {a.shape}")


def run_batch(
    cpg_params,
    u,
    v,
    steps: int,
    i_dc,
    *,
    stimulus=None,
    feedback=None,
    filter_params=None,
    filter_u=None,
    filter_v=None,
    lowpass=None,
    record: bool = False,
) -> BatchResult:
    """Step a population of B networks, each with its own genome, with one compiled kernel.

    Parameters (B networks):

    * ``cpg_params``: (B, 36) packed CPGs (:func:`pack_cpg`), or a list of genomes.
    * ``u``, ``v``: (B, 4, 3) states.
    * ``i_dc``: scalar, (steps,) shared, or (B, steps).
    * ``stimulus``: None, (steps,) shared or (B, steps) impulse trains; needs filters.
    * ``feedback``: None or (B, steps, 4, 2) input to neurons A and B.
    * ``filter_params``: None, or (B, 69) packed filters (:func:`corob.model.filter.pack_filter`)
      or a list of filter genomes; then ``filter_u``, ``filter_v`` (B, 6) and ``lowpass`` (B,)
      (zeros if omitted).  All B networks have a filter, or none does.
    * ``record``: also return the u trace (B, steps, 4, 3) and the filter output (B, steps, 4).

    Every network's result equals :meth:`CPG.advance` / :meth:`CPG.record` of the same genome
    and state to rounding (the vectorised path fuses multiply-adds in other places than the
    one-network path, so the last bits differ; chaotic genomes amplify that); networks do
    not interact.
    """
    steps = _check_steps(steps)
    cp = _pack_many(cpg_params, pack_cpg, lambda g: _as_cpg_genome(g).cpg, CPG_PACK_SIZE, "cpg_params")
    nb = cp.shape[0]
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    for name, a in (("u", u), ("v", v)):
        if a.shape != (nb, N_LIMBS, N_NEURONS):
            raise ValueError(f"{name} must have shape ({nb}, 4, 3), got {a.shape}")
    idc = _per_step_batch(i_dc, steps, nb, "i_dc")
    fb = None
    if feedback is not None:
        f = np.asarray(feedback, dtype=np.float64)
        if f.ndim != 4 or f.shape[0] != nb or f.shape[2:] != (N_LIMBS, 2) or f.shape[1] < steps:
            raise ValueError(f"feedback must have shape ({nb}, steps >= {steps}, 4, 2), got {f.shape}")
        fb = np.ascontiguousarray(f[:, :steps].transpose(1, 3, 2, 0).reshape(steps, 8, nb))
    fp = None
    if filter_params is not None:
        fp = _pack_many(filter_params, pack_filter, lambda g: as_filter_genome(g).params, FILTER_PACK_SIZE,
                        "filter_params")
        if fp.shape[0] != nb:
            raise ValueError(f"filter_params has {fp.shape[0]} filters for {nb} CPGs")
    elif stimulus is not None:
        raise ValueError("a stimulus needs filters: pass filter_params")
    st = Stepper(
        cp.T,
        u.reshape(nb, N_UNITS).T,
        v.reshape(nb, N_UNITS).T,
        None if fp is None else fp.T,
        None if fp is None else _state_rows(filter_u, nb, "filter_u"),
        None if fp is None else _state_rows(filter_v, nb, "filter_v"),
        None if fp is None else (np.zeros(nb) if lowpass is None else np.asarray(lowpass, dtype=np.float64)),
    )
    stim = None if stimulus is None else _per_step_batch(stimulus, steps, nb, "stimulus")
    tr_u = np.empty((steps, N_UNITS, nb)) if record else None
    tr_out = np.zeros((steps, N_LIMBS, nb)) if record else None
    st.step(steps, idc, stim, fb, tr_u=tr_u, tr_out=tr_out)
    return BatchResult(
        u=st.u.T.reshape(nb, N_LIMBS, N_NEURONS).copy(),
        v=st.v.T.reshape(nb, N_LIMBS, N_NEURONS).copy(),
        filter_u=None if fp is None else st.fu.T.copy(),
        filter_v=None if fp is None else st.fv.T.copy(),
        lowpass=None if fp is None else st.lp.copy(),
        trace=None if not record else tr_u.transpose(2, 0, 1).reshape(nb, steps, N_LIMBS, N_NEURONS),
        filter_out=None if not record or fp is None else tr_out.transpose(2, 0, 1).copy(),
    )


def _pack_many(items, pack, decode, size, name):
    if isinstance(items, np.ndarray) and items.dtype.kind == "f":
        if items.ndim != 2 or items.shape[1] != size:
            raise ValueError(f"{name} must have shape (B, {size}), got {items.shape}")
        return np.ascontiguousarray(items)
    try:
        return np.stack([pack(decode(g)) for g in items])
    except GenomeError:
        raise
    except TypeError:
        raise ValueError(f"{name} must be a (B, {size}) array or a list of genomes") from None


def _state_rows(x, nb, name):
    if x is None:
        return np.zeros((N_FILTER, nb))
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (nb, N_FILTER):
        raise ValueError(f"{name} must have shape ({nb}, 6), got {a.shape}")
    return a.T
