"""Beats from trackers that cannot live in corob's environment, run by another interpreter.

madmom (Böck et al.: RNN beat activations + a dynamic Bayesian network) pins old NumPy and
its PyPI release (0.16.1) fails to import on Python >= 3.10; Beat This! (Foscarin et al.,
ISMIR 2024) needs torch and downloads its weights at first use.  So ``benchmarks/onsets.py``
runs this file with ``--external-python PY`` (an interpreter where they are installed) and
reads JSON back: ``{"tracker": {"file": [beat times] | "error: ..."}}``.

    PY benchmarks/beats_external.py FILE...
"""

from __future__ import annotations

import contextlib
import json
import sys


def _madmom(files):
    from madmom.features.beats import DBNBeatTrackingProcessor, RNNBeatProcessor

    rnn, dbn = RNNBeatProcessor(), DBNBeatTrackingProcessor(fps=100)
    return {f: [float(t) for t in dbn(rnn(f))] for f in files}


def _beat_this(files):
    from beat_this.inference import File2Beats

    f2b = File2Beats(checkpoint_path="final0", device="cpu", dbn=False)
    return {f: [float(t) for t in f2b(f)[0]] for f in files}


def main(files):
    out = {}
    for name, run in (("madmom DBN", _madmom), ("Beat This!", _beat_this)):
        try:
            with contextlib.redirect_stdout(sys.stderr):  # download notices would corrupt the JSON
                out[name] = run(files)
        except Exception as e:  # the table says why a column is empty
            cause = e.__cause__ or e.__context__
            why = f"{type(e).__name__}: {e}" + (f" (from {type(cause).__name__}: {cause})" if cause else "")
            out[name] = {f: f"error: {why}" for f in files}
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1:])
