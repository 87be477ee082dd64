"""Where a figure was measured: the versions and the machine that decide its last bits (docs/model.md §13).

Every recorded figure (a preset's measurements, its tempo map, a benchmark's output) carries the
fingerprint of the machine that measured it, :func:`current`.  Two fingerprints with the same
:func:`bits_key` give the same bits for every figure of corob's core: the same versions of the
libraries that compute them (MuJoCo, numba and llvmlite, NumPy, SciPy, Python), the same
architecture and C library, and the same class of C library code (glibc picks its FMA variants of
exp, sin and cos at run time, so an x86-64 CPU with FMA and AVX2 and one without differ).  What the
key leaves out was measured not to matter (docs/model.md §13): the CPU model, AVX-512, and numba's
target (the kernels fuse only where they say so, :func:`corob.model.neuron.fma`).

Reading the fingerprint imports none of those libraries: versions come from the installed
distributions' metadata.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata

__all__ = ["LIBRARIES", "LINE_PREFIX", "current", "bits_key", "same_bits", "differences", "describe", "line"]

#: The distributions whose versions decide the bits of corob's figures, and corob itself.
LIBRARIES = ("corob", "mujoco", "numba", "llvmlite", "numpy", "scipy")
#: How a benchmark's output says where it was measured; benchmarks/against.py skips such a line.
LINE_PREFIX = "measured on "
#: The CPU flags recorded; only ``fma`` and ``avx2`` (glibc's variant choice) are part of the bits key.
_FLAGS = ("fma", "avx2", "avx512f")


def _version(dist: str) -> str | None:
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def _cpu() -> tuple[str, set[str]]:
    """The CPU's model name and flags, from /proc/cpuinfo where there is one (Linux)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and value.strip():
                    model = value.strip()
                elif key in ("flags", "Features"):
                    flags = set(value.split())
                    break
    except OSError:
        pass
    return model, flags


def _numba_target() -> str:
    """The CPU numba compiles the kernels for: ``NUMBA_CPU_NAME``, else the host's (LLVM's name)."""
    name = os.environ.get("NUMBA_CPU_NAME")
    if name:
        return name
    try:
        from llvmlite import binding

        return str(binding.get_host_cpu_name())
    except Exception:  # llvmlite missing or unusable: the fingerprint still records the rest
        return "unknown"


def current() -> dict:
    """This machine's fingerprint: library versions, Python, architecture, C library, CPU model and the
    flags that change code (FMA, AVX2, AVX-512), and numba's target CPU.  A plain JSON-able dict."""
    model, flags = _cpu()
    libc = " ".join(x for x in platform.libc_ver() if x) or platform.system()
    return {
        "versions": {"python": platform.python_version(), **{d: _version(d) for d in LIBRARIES}},
        "machine": platform.machine(),
        "libc": libc,
        "cpu": model,
        "flags": [f for f in _FLAGS if f in flags],
        "numba_target": _numba_target(),
    }


def bits_key(fp: dict) -> tuple:
    """What decides the bits of a figure (module docstring): versions but corob's own, architecture, C
    library, and whether the CPU has FMA and AVX2.  corob's version is left out: its code is what the
    drift test checks."""
    v = dict(fp.get("versions") or {})
    v.pop("corob", None)
    flags = set(fp.get("flags") or ())
    return (tuple(sorted(v.items())), fp.get("machine"), fp.get("libc"), {"fma", "avx2"} <= flags)


def same_bits(a: dict | None, b: dict | None) -> bool:
    """Whether figures measured on fingerprint ``a`` must come out bit for bit the same on ``b``."""
    return bool(a) and bool(b) and bits_key(a) == bits_key(b)


def differences(recorded: dict | None, here: dict | None) -> list[str]:
    """What differs between two fingerprints, one short phrase each (empty: nothing recorded differs)."""
    if not recorded:
        return ["no fingerprint recorded"]
    here = here or {}
    out = []
    rv, hv = recorded.get("versions") or {}, here.get("versions") or {}
    for k in sorted(set(rv) | set(hv)):
        if rv.get(k) != hv.get(k):
            out.append(f"{k} {rv.get(k)} -> {hv.get(k)}")
    for k in ("machine", "libc", "cpu", "numba_target"):
        if recorded.get(k) != here.get(k):
            out.append(f"{k} {recorded.get(k)!r} -> {here.get(k)!r}")
    rf, hf = set(recorded.get("flags") or ()), set(here.get("flags") or ())
    if rf != hf:
        out.append(f"flags {sorted(rf)} -> {sorted(hf)}")
    return out


def describe(fp: dict) -> str:
    """One line: the CPU, its flags, numba's target and the versions."""
    v = fp.get("versions") or {}
    libs = ", ".join(f"{k} {v[k]}" for k in ("mujoco", "numba", "numpy", "scipy", "python") if v.get(k))
    flags = "+".join(fp.get("flags") or ()) or "no FMA"
    return f"{fp.get('cpu')} ({fp.get('machine')}, {flags}; numba target {fp.get('numba_target')}; {fp.get('libc')}): {libs}"


def line() -> str:
    """The line a benchmark prints first: where its figures were measured (:data:`LINE_PREFIX` + :func:`describe`)."""
    return LINE_PREFIX + describe(current())
