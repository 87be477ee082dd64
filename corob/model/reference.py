"""Plain NumPy implementation of the CPG and filter step, written term by term from docs/model.md §1.2 and 3.

It is the slow reference that the compiled kernels of ``corob.model.cpg`` are tested and
benchmarked against; nothing in the library's hot paths uses it.
"""

from __future__ import annotations

import numpy as np

from corob import units
from corob.model.genome import CPGParams, FilterParams, IMPULSE_HEIGHT


def _h(x):
    return np.maximum(x, 0.0)


def cpg_step(p: CPGParams, u, v, i_dc, z):
    """One Euler step of docs/model.md §1.2.  u, v (4, 3); z (4, 3) per-neuron input.  Returns (u, v)."""
    dt = units.DT_CU
    hu = _h(u)
    gate = 1.0 / (1.0 + np.exp(p.kappa * (u - p.u0)))
    du = -u - p.a * gate * v + p.bias + hu @ p.intra.T
    un = u + dt * du
    vn = v + dt * (-p.gamma * v + p.b * hu)
    un[:, 2] += dt * (p.inter @ hu[:, 2])
    un += dt * (z + p.drive * i_dc)
    return un, vn


def filter_step(p: FilterParams, fu, fv, i_f):
    """One Euler step of the filter (docs/model.md §3.1) with low-passed input ``i_f``.  Returns (fu, fv, out (4,))."""
    dt = units.DT_CU
    fh = _h(fu)
    gate = 1.0 / (1.0 + np.exp(p.kappa * (fu - p.u0)))
    un = fu + dt * (-fu - p.a * gate * fv + p.bias)
    vn = fv + dt * (-p.gamma * fv + p.b * fh)
    un += dt * (p.weights @ fh)
    un += dt * (p.gains * i_f)
    out = p.output @ _h(un - p.threshold)
    return un, vn, out


def run(p: CPGParams, u, v, steps, i_dc, feedback=None, filt: FilterParams | None = None, fu=None, fv=None,
        stimulus=None, lowpass=0.0):
    """Run ``steps`` steps; returns (u, v, trace (steps, 4, 3), filter_out (steps, 4), fu, fv, lowpass)."""
    u = np.array(u, dtype=float)
    v = np.array(v, dtype=float)
    idc = np.broadcast_to(np.asarray(i_dc, dtype=float), (steps,)) if np.ndim(i_dc) == 0 else np.asarray(i_dc)
    trace = np.empty((steps, 4, 3))
    fout = np.zeros((steps, 4))
    if filt is not None:
        fu = np.array(fu, dtype=float)
        fv = np.array(fv, dtype=float)
        f = filt.rate * units.DT_CU
        decay = np.exp(-f)
    for n in range(steps):
        z = np.zeros((4, 3))
        if feedback is not None:
            z[:, :2] = feedback[n]
        if filt is not None:
            s = 0.0 if stimulus is None else stimulus[n]
            lowpass = lowpass * decay + IMPULSE_HEIGHT * f * s
            fu, fv, out = filter_step(filt, fu, fv, lowpass)
            z[:, 2] = out
            fout[n] = out
        u, v = cpg_step(p, u, v, idc[n], z)
        trace[n] = u
    return u, v, trace, fout, fu, fv, lowpass
