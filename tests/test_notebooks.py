"""Every notebook in notebooks/ runs headless without error, and is stored with outputs stripped.

Notebooks are found by glob, so new ones are picked up without touching this file.  Each runs
in its own folder (as Jupyter runs it) on the ``python3`` kernel, which jupyter_client starts
with this interpreter, with ``COROB_NB_BUDGET=small`` and the non-interactive ``Agg`` backend.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")

ROOT = Path(__file__).resolve().parents[1]
NB_DIR = ROOT / "notebooks"
NOTEBOOKS = sorted(NB_DIR.glob("*.ipynb"))
CELL_TIMEOUT_S = 600
_ANSI = re.compile(r"\x1b\[[0-9;]*m")  # colour codes in IPython tracebacks


def _stored_notebooks() -> list[Path]:
    """Notebooks git tracks or would add (not ignored); every notebook on disk without git."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "--", "notebooks"],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return NOTEBOOKS
    return sorted({ROOT / p for p in out.splitlines() if p.endswith(".ipynb") and (ROOT / p).exists()})


def test_notebooks_exist():
    assert NOTEBOOKS, f"no notebooks in {NB_DIR}"


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_runs(path, monkeypatch):
    monkeypatch.setenv("COROB_NB_BUDGET", "small")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    monkeypatch.setenv("PYDEVD_DISABLE_FILE_VALIDATION", "1")  # quiet the debugger's warning on frozen modules
    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, kernel_name="python3", timeout=CELL_TIMEOUT_S,
                                     resources={"metadata": {"path": str(path.parent)}})
    try:
        client.execute()  # in memory: the file on disk is left as it is
    except nbclient.exceptions.CellExecutionError as e:
        pytest.fail(f"{path.name}: a cell failed\n{_ANSI.sub('', str(e))}", pytrace=False)
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"]
    assert not errors, f"{path.name}: error outputs {[(o.ename, o.evalue) for o in errors]}"


@pytest.mark.parametrize("path", _stored_notebooks(), ids=lambda p: p.name)
def test_notebook_outputs_stripped(path):
    nb = nbformat.read(path, as_version=4)
    dirty = [i for i, c in enumerate(nb.cells)
             if c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, (f"{path.relative_to(ROOT)}: code cells {dirty} keep outputs or execution counts; "
                       f"strip them (e.g. `jupyter nbconvert --clear-output --inplace {path.relative_to(ROOT)}`)")


def test_notebooks_import_only_public_api():
    """Style habit 15: no private corob names (``corob.x._y`` or ``from corob... import _y``)."""
    bad = re.compile(r"(corob(\.\w+)*\._\w+)|(from\s+corob[\w.]*\s+import\s+[^\n]*\b_\w+)")
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        for i, c in enumerate(nb.cells):
            if c.cell_type == "code":
                m = bad.search(c.source)
                assert m is None, f"{path.name} cell {i}: private corob name {m.group(0)!r}"
