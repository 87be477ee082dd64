"""The source tree's structure, read with ``ast``: layers, no import cycles, no private names across modules.

These read the real files of ``corob/`` and ``app/`` (no imports are executed), so a new module
or a new import is checked the moment it is written.
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: corob's layers, lowest first (the list in corob/__init__.py's docstring): a module may import
#: only from its own layer and those before it. A folder is one layer, except ``paper/``, whose
#: data sits low and whose analyses sit on top; top-level modules are placed one by one.
LAYERS = [
    ("foundations", {"corob.units", "corob.errors", "corob.checks", "corob.seeds", "corob.fingerprint"}),
    ("model", {"corob.model"}),
    ("paper data", {"corob.paper.data"}),
    ("measures", {"corob.measures"}),
    ("simulation", {"corob.sim"}),
    ("media", {"corob.media"}),
    ("store", {"corob.presets"}),
    ("evolution", {"corob.evolve"}),
    ("paper analyses", {"corob.paper.stats"}),
    ("command line", {"corob.cli"}),
]
#: Packages whose __init__ only names its modules (no layer of its own: importing it runs nothing).
NAMING_PACKAGES = {"corob", "corob.paper"}


#: Known departures, each to be removed when fixed (the tests fail if one is fixed and still listed):
#: the preset store still holding the pipelines that build presets by evolution.
KNOWN_PRIVATE: set = set()
KNOWN_UPWARD: set = set()


def _modules(package: str) -> dict[str, Path]:
    """Dotted module name -> file, for every .py file of a package folder."""
    out = {}
    for p in sorted((ROOT / package).rglob("*.py")):
        rel = p.relative_to(ROOT).with_suffix("")
        parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
        out[".".join(parts)] = p
    return out


def _is_package(name: str, files: dict[str, Path]) -> bool:
    return files[name].name == "__init__.py"


def _imports(name: str, path: Path, files: dict[str, Path]):
    """(imported module, imported names, line) for every import of a module, relative ones resolved.

    Imports under ``if TYPE_CHECKING:`` are left out: they never run.
    """
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    pkg = name if _is_package(name, files) else name.rpartition(".")[0]
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, (), node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[:len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            names = tuple(a.name for a in node.names)
            # "from corob import analysis" imports the module corob.measures.analysis
            subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in files]
            if subs:
                for s in subs:
                    yield s, (), node.lineno
                rest = tuple(n for n in names if f"{mod}.{n}" not in files)
                if rest:
                    yield mod, rest, node.lineno
            else:
                yield mod, names, node.lineno


def _graph(files):
    """Module -> set of the tree's modules it imports (a package import counts as its __init__)."""
    g = {m: set() for m in files}
    for m, p in files.items():
        for target, _, _ in _imports(m, p, files):
            t = target
            while t and t not in files:
                t = t.rpartition(".")[0]
            if t and t != m and not m.startswith(t + "."):  # a submodule importing its own package's __init__
                g[m].add(t)
    return g


CORE = _modules("corob")
APP = _modules("app")
ALL = {**CORE, **APP}


def _cycles(g):
    """Every strongly connected component with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in g:
        if v not in index:
            visit(v)
    return out


def test_the_structure_checks_see_the_tree():
    assert {"corob.model.cpg", "corob.evolve.engine", "corob.evolve", "app.session"} <= set(ALL)
    g = _graph(ALL)
    assert "corob.model.cpg" in g["corob.sim.robot"] and "corob.sim.body" in g["corob.sim.robot"]
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles():
    """Including imports inside functions: a lazy import hides a cycle, it does not remove it."""
    cycles = _cycles(_graph(ALL))
    assert not cycles, cycles


def test_no_private_names_imported_across_modules():
    bad = []
    for m, p in ALL.items():
        for target, names, line in _imports(m, p, ALL):
            if target == m:
                continue
            for n in names:
                if n.startswith("_") and not n.startswith("__"):
                    bad.append(f"{p.relative_to(ROOT)}: from {target} import {n}")
        # module._private through an imported module: "from corob import cpg" then cpg._run
        tree = ast.parse(p.read_text())
        aliases = {}
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module and not node.level:
                for a in node.names:
                    if f"{node.module}.{a.name}" in ALL:
                        aliases[a.asname or a.name] = f"{node.module}.{a.name}"
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name in ALL:
                        aliases[a.asname or a.name.split(".")[0]] = a.name
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id in aliases
                    and aliases[node.value.id] != m and node.attr.startswith("_") and not node.attr.startswith("__")):
                bad.append(f"{p.relative_to(ROOT)}: {node.value.id}.{node.attr}")
    assert set(bad) - KNOWN_PRIVATE == set(), "\n".join(sorted(set(bad) - KNOWN_PRIVATE))
    assert KNOWN_PRIVATE <= set(bad), f"fixed, remove from KNOWN_PRIVATE: {sorted(KNOWN_PRIVATE - set(bad))}"


def _layer(name: str):
    """The layer index of a core module (corob.sim.body -> simulation's), None for a naming package."""
    if name in NAMING_PACKAGES:
        return None
    for i, (_, prefixes) in enumerate(LAYERS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return i
    raise KeyError(name)


def test_the_core_never_imports_the_app():
    bad = [f"{m} imports {t}" for m, ts in _graph(ALL).items() if m.startswith("corob") for t in ts
           if t.startswith("app")]
    assert not bad, "\n".join(bad)


def test_every_core_module_has_a_layer_and_imports_only_downward():
    missing = []
    for m in CORE:
        try:
            _layer(m)
        except KeyError:
            missing.append(m)
    assert missing == [], f"add these modules to a layer in corob/__init__.py and tests/test_structure.py: {missing}"
    bad = []
    for m, targets in _graph(CORE).items():
        if _layer(m) is None:
            continue
        for t in targets:
            if _layer(t) is not None and _layer(t) > _layer(m):
                bad.append(f"{m} imports {t}")
    assert set(bad) - KNOWN_UPWARD == set(), "\n".join(sorted(set(bad) - KNOWN_UPWARD))
    assert KNOWN_UPWARD <= set(bad), f"fixed, remove from KNOWN_UPWARD: {sorted(KNOWN_UPWARD - set(bad))}"


def test_the_folders_are_the_layers():
    """A newcomer reads the layers off the tree: every core module lives in a layer's folder, except the
    foundations, the store and the command line, which sit at the top of the package."""
    top = {m for m in CORE if m.count(".") == 1 and not _is_package(m, CORE)}
    assert top == {"corob.units", "corob.errors", "corob.checks", "corob.seeds", "corob.fingerprint", "corob.presets", "corob.cli"}
    folders = {m.split(".")[1] for m in CORE if m.count(".") >= 2}
    assert folders == {"model", "paper", "measures", "sim", "media", "evolve"}
    for m in CORE:
        if m.count(".") >= 2 and m.split(".")[1] != "paper":  # one folder, one layer
            assert _layer(m) == _layer(".".join(m.split(".")[:2])), m


def test_package_inits_only_name_their_modules_or_reexport_their_own():
    """Importing corob, corob.model or corob.sim runs nothing heavy: an __init__ imports only its own submodules."""
    for m, p in CORE.items():
        if not _is_package(m, CORE):
            continue
        for target, _, line in _imports(m, p, CORE):
            assert target.startswith(m + ".") or target in ("__future__",), f"{p.relative_to(ROOT)}:{line}: {target}"


@pytest.mark.parametrize("package", ["corob", "corob.model", "corob.paper", "corob.measures", "corob.sim",
                                     "corob.media", "corob.evolve", "app"])
def test_each_package_says_what_it_exports(package):
    init = ALL[package]
    tree = ast.parse(init.read_text())
    names = [t.id for n in tree.body if isinstance(n, ast.Assign) for t in n.targets if isinstance(t, ast.Name)]
    assert "__all__" in names and ast.get_docstring(tree)


# --- every reference to the model description resolves --------------------------------------

MODEL_DOC = ROOT / "docs" / "model.md"
#: Where users and readers meet references: code and its command output, tests, presets, notebooks.
REFERENCE_FOLDERS = ("corob", "app", "tests", "presets", "notebooks", "benchmarks")


def _doc_index():
    """Section numbers of docs/model.md ("4", "6.3") and the numbered items of each ({"10": {1, ..., 15}})."""
    import re

    sections, items, current = set(), {}, None
    for line in MODEL_DOC.read_text().splitlines():
        m = re.match(r"#{2,3} (\d+(?:\.\d+)?)\.? ", line)
        if m:
            current = m.group(1)
            sections.add(current)
            continue
        m = re.match(r"(\d+)\. ", line)
        if m and current is not None:
            items.setdefault(current, set()).add(int(m.group(1)))
    return sections, items


def _reference_files():
    files = [ROOT / "README.md"]
    for folder in REFERENCE_FOLDERS:
        for p in sorted((ROOT / folder).rglob("*")):
            if p.is_file() and not p.is_symlink() and p.suffix in (".py", ".md", ".json", ".ipynb") \
                    and "__pycache__" not in p.parts and "data/presets" not in p.as_posix():
                files.append(p)
    return files


def test_the_model_doc_has_every_section_the_code_cites():
    sections, items = _doc_index()
    assert {str(n) for n in range(1, 13)} <= sections and {"1.2", "6.3", "8.6", "11.1", "11.2"} <= sections
    assert items["10"] == set(range(1, 16)) and items["11.1"] == set(range(1, 9)) == items["11.2"]


def test_every_model_reference_resolves_to_a_section_and_item_of_the_shipped_doc():
    import re

    sections, items = _doc_index()
    ref = re.compile(r"model\.md §(\d+(?:\.\d+)?)(?:,? items? (\d+)(?: and (\d+))?)?"
                     r"|model\.md sections ((?:\d+(?:\.\d+)?(?:, | and )?)+)"
                     r"|, §(\d+(?:\.\d+)?)(?: item (\d+))?")
    bad, seen = [], 0
    for p in _reference_files():
        text = p.read_text(encoding="utf-8", errors="replace")
        rel = p.relative_to(ROOT)
        for line_no, line in enumerate(text.splitlines(), 1):
            if re.search(r"\bMODEL[ .]?(\d|md|section)", line):
                bad.append(f"{rel}:{line_no}: an old MODEL reference")
            for m in ref.finditer(line):
                seen += 1
                if m.group(4):
                    for sec in re.findall(r"\d+(?:\.\d+)?", m.group(4)):
                        if sec not in sections:
                            bad.append(f"{rel}:{line_no}: no section {sec}")
                    continue
                sec = m.group(1) or m.group(5)
                its = [int(x) for x in (m.group(2), m.group(3), m.group(6)) if x]
                if sec not in sections:
                    bad.append(f"{rel}:{line_no}: no section {sec}")
                for k in its:
                    if k not in items.get(sec, ()):
                        bad.append(f"{rel}:{line_no}: no item {k} in section {sec}")
    assert seen > 200
    assert not bad, "\n".join(bad)


def test_the_package_ships_the_model_doc():
    import importlib.resources

    shipped = Path(importlib.resources.files("corob") / "data" / "model.md")
    assert shipped.read_text() == MODEL_DOC.read_text()


def test_the_app_layer_imports_itself_relatively_so_it_works_as_corob_app():
    """Installed, app/ is the package corob_app (no top-level "app" to collide with another's)."""
    bad = []
    for m, p in APP.items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").split(".")[0] == "app":
                bad.append(f"{p.relative_to(ROOT)}:{node.lineno}: from {node.module} import ...")
            elif isinstance(node, ast.Import) and any(a.name.split(".")[0] == "app" for a in node.names):
                bad.append(f"{p.relative_to(ROOT)}:{node.lineno}: import app...")
    assert not bad, "\n".join(bad)
    tomllib = pytest.importorskip("tomllib")
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert cfg["project"]["scripts"]["corob"] == "corob_app.cli:main"
    assert "corob_app" in cfg["tool"]["setuptools"]["packages"] and "app" not in cfg["tool"]["setuptools"]["packages"]
    assert (ROOT / "corob_app").resolve() == (ROOT / "app").resolve()


def test_corob_model_prints_a_section_of_the_shipped_doc(capsys):
    from corob import cli

    assert cli.main(["model", "10"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("## 10. ") and "\n15. " in out and "## 11." not in out
    assert cli.main(["model", "6.3"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("### 6.3 ") and "### 6.4" not in out and "420" in out
    assert cli.main(["model", "15"]) == 2
    assert "no section 15; sections: 1, 1.1" in capsys.readouterr().err


def test_errors_that_name_an_option_or_a_package_to_install_are_user_errors():
    """The command line reports a UserError as one line and anything else as a bug (corob.errors): a
    message that names an option (--x) or says what to pip install is for the user, so its class must be one."""
    bad = []
    for m, p in ALL.items():
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Raise) and isinstance(node.exc, ast.Call) and isinstance(node.exc.func, ast.Name) \
                    and node.exc.func.id in ("ValueError", "RuntimeError", "TypeError", "Exception"):
                text = ast.unparse(node.exc)
                if "pip install" in text or re.search(r"[\"'{ ]--[a-z]", text):
                    bad.append(f"{p.relative_to(ROOT)}:{node.lineno}: {text[:90]}")
    assert not bad, "\n".join(bad)


def test_the_packaging_is_a_simple_layout_with_every_data_folder_declared():
    """What keeps ``pip install -e .`` silent: each package at its own path from the root (setuptools then
    writes a plain .pth, no import hook and no warning about it), and every folder of files inside a
    package listed as a package, its files as package data (else setuptools warns that it installs
    a folder "as data")."""
    tomllib = pytest.importorskip("tomllib")
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert cfg["package-dir"] == {"": "."}
    packages = set(cfg["packages"])
    for pkg in packages:
        assert (ROOT / pkg.replace(".", "/")).is_dir(), pkg
    for top in {p.split(".")[0] for p in packages}:
        for folder in (ROOT / top).rglob("*"):
            if folder.is_dir() and "__pycache__" not in folder.parts and any(f.is_file() for f in folder.iterdir()):
                dotted = ".".join(folder.relative_to(ROOT).parts)
                assert dotted in packages, f"{dotted} holds files but is not listed in [tool.setuptools] packages"
    for pkg, globs in cfg["package-data"].items():
        assert pkg in packages and all("/" not in g for g in globs), (pkg, globs)


def test_the_command_line_parsers_import_no_runtime_module():
    # `corob --help` and `corob model` stay quick (issue 21: 1.1 s when duet's parser sat beside its
    # session and pulled in scipy.signal); the runtime comes with the command that runs.
    code = ("import sys; from corob_app.cli import build_parser; build_parser().parse_args(['model']); "
            "heavy = ('scipy', 'mujoco', 'numba', 'rerun', 'sounddevice', 'deap', 'aubio', 'corob.measures', "
            "'corob.sim', 'corob.presets'); "
            "print(sorted({m.split('.')[0] if not m.startswith('corob') else m for m in sys.modules "
            "if m.startswith(heavy)}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]", out
