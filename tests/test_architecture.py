"""The library stays a library (no front-end imports, no prints, no exits), one import name, no import circles."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest
import tomllib

ROOT = Path(__file__).resolve().parents[1]
LIB = ROOT / "registration"
PACKAGES = {"registration": "scanqc.registration", "app": "scanqc.app"}  # repository folder -> import name
FRONT_ENDS = ("scanqc.app", "viser", "fastapi", "typer", "uvicorn")


def test_importing_the_library_loads_no_front_end():
    code = (
        "import sys, scanqc.registration; from scanqc.registration import align, load, prepare, inspect; "
        f"bad=[m for m in {FRONT_ENDS!r} if m in sys.modules or any(k.startswith(m+'.') for k in sys.modules)]; "
        "print(','.join(bad))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd="/")
    assert p.stdout.strip() == "", f"scanqc.registration imported: {p.stdout}"


def _imported(node) -> list[str]:
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0:
        return [node.module or ""]
    return []


def test_library_never_prints_exits_or_asserts():
    offenders = []
    for f in LIB.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id in ("print", "exit", "quit")
            ):
                offenders.append(f"{f.name}:{node.lineno} {node.func.id}()")
            if (
                isinstance(node, ast.Attribute)
                and node.attr in ("exit", "_exit")
                and getattr(node.value, "id", "") in ("sys", "os")
            ):
                offenders.append(f"{f.name}:{node.lineno} {node.value.id}.{node.attr}")
            if isinstance(node, ast.Assert):
                offenders.append(f"{f.name}:{node.lineno} assert")
            for n in _imported(node):
                if any(n == m or n.startswith(m + ".") for m in FRONT_ENDS):
                    offenders.append(f"{f.name}:{node.lineno} imports {n}")
    assert not offenders, offenders


def _python_files():
    for folder in ("registration", "app", "tests", "bench", "scripts"):
        yield from sorted((ROOT / folder).rglob("*.py"))


def test_everything_imports_the_one_package_name():
    """``registration`` and ``app`` are other distributions' names on PyPI: nothing imports them top-level."""
    bad = []
    for f in _python_files():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level and f.relative_to(ROOT).parts[0] in PACKAGES:
                bad.append(f"{f.relative_to(ROOT)}:{node.lineno} relative import")
            for n in _imported(node):
                if n.split(".")[0] in PACKAGES:
                    bad.append(f"{f.relative_to(ROOT)}:{node.lineno} imports {n}")
    assert not bad, bad


def test_the_distribution_lists_every_package_under_scanqc():
    """pyproject's explicit package list (a package-dir mapping cannot be found automatically) is the folders'."""
    conf = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert conf["package-dir"] == {v: k for k, v in PACKAGES.items()}
    found = sorted(
        PACKAGES[d.parts[0]] + "".join("." + p for p in d.parts[1:])
        for d in (init.parent.relative_to(ROOT) for k in PACKAGES for init in (ROOT / k).rglob("__init__.py"))
    )
    assert sorted(conf["packages"]) == found


@pytest.mark.slow
def test_the_wheel_installs_only_scanqc(tmp_path):
    """Nothing but ``scanqc/`` (and the distribution's metadata) lands at the top of site-packages. Built from a
    copy of the sources, so no build/ or egg-info is left in the checkout."""
    import shutil
    import zipfile

    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("registration", "app", "static"):
        skip = shutil.ignore_patterns("__pycache__", "*.so")
        shutil.copytree(ROOT / name, src / name, ignore=skip)
    cmd = [
        sys.executable,
        "-m",
        "pip",
        "wheel",
        "-q",
        "--no-deps",
        "--no-build-isolation",
        "-w",
        str(tmp_path),
        str(src),
    ]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    (wheel,) = tmp_path.glob("scanqc-*.whl")
    tops = {n.split("/")[0] for n in zipfile.ZipFile(wheel).namelist()}
    assert {t for t in tops if not t.endswith((".dist-info", ".data"))} == {"scanqc"}, tops
    names = zipfile.ZipFile(wheel).namelist()
    assert "scanqc/registration/pairwise/pipeline.py" in names and "scanqc/app/cli/__init__.py" in names
    assert "scanqc/registration/kernels/native/fpfh.c" in names


def import_graph() -> dict[str, set[str]]:
    """Module -> the package modules it imports, function-local and TYPE_CHECKING imports included."""
    mods = {}
    for folder, name in PACKAGES.items():
        for f in (ROOT / folder).rglob("*.py"):
            parts = list(f.relative_to(ROOT / folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join([name, *parts])] = f
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m, f in mods.items():
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
            else:
                targets = _imported(node)
            edges[m] |= {t for t in targets if t in mods and t != m}
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    for root in edges:
        if root in index:
            continue
        work = [(root, iter(sorted(edges[root])))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = len(index)
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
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
    return out


def test_no_import_circles():
    """Every import counts, function-local ones too: a lazy import may keep start-up fast, never hide a circle."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]  # the detector works
    assert cycles(import_graph()) == []


def _area(module: str) -> str:
    """The library area a module belongs to: its folder, "root" for the root modules, "warm" for the installer's
    warm-up (it compiles every area's kernels, so it sits above them all)."""
    parts = module.split(".")
    if parts[:2] != ["scanqc", "registration"]:
        return "app"
    if len(parts) == 2:
        return "root"
    if (LIB / parts[2]).is_dir():
        return parts[2]
    return "warm" if parts[2] == "warm" else "root"


def test_the_library_areas_form_layers():
    """Between folders too there is no circle (cad and gdt, the root and a stage), and the root modules lean only
    on the compiled kernels: the tree is the architecture."""
    areas: dict[str, set[str]] = {}
    for m, targets in import_graph().items():
        for t in targets:
            a, b = _area(m), _area(t)
            if a != b and "app" not in (a, b):
                areas.setdefault(a, set()).add(b)
    for a in list(areas.values()):
        for b in a:
            areas.setdefault(b, set())
    assert cycles(areas) == [], areas
    assert areas.get("root", set()) <= {"kernels"}, areas["root"]


def test_the_library_root_is_small_and_every_area_says_what_it_holds():
    """At most a dozen modules at the root; each folder's ``__init__`` has a docstring (its charter)."""
    root_modules = sorted(f.name for f in LIB.glob("*.py"))
    assert len(root_modules) <= 12, root_modules
    for init in [*LIB.rglob("__init__.py"), *(ROOT / "app").rglob("__init__.py")]:
        doc = ast.get_docstring(ast.parse(init.read_text()))
        assert doc and len(doc.split()) >= 8, f"{init.relative_to(ROOT)} needs a charter"


def test_modules_and_functions_stay_small():
    """Modules under 450 lines, functions under 80: one concept a module, one step a function."""
    too_big = []
    for f in [*LIB.rglob("*.py"), *(ROOT / "app").rglob("*.py")]:
        text = f.read_text()
        n = len(text.splitlines())
        if n > 450:
            too_big.append(f"{f.relative_to(ROOT)}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 80:
                too_big.append(
                    f"{f.relative_to(ROOT)}:{node.lineno} {node.name}() {node.end_lineno - node.lineno + 1} lines"
                )
    assert not too_big, too_big


def test_the_front_ends_share_one_request_model_per_job():
    """The CLI, the API and the UI build the same request models (no front end parses options itself)."""
    root = ROOT / "app"
    users = {
        m: [
            f.relative_to(root).as_posix() for f in root.rglob("*.py") if m in f.read_text() and f.name != "requests.py"
        ]
        for m in ("InspectRequest", "AlignRequest", "StitchRequest")
    }
    for model, files in users.items():
        assert any(f.startswith("cli/") for f in files), (model, files)
        assert any(f.startswith("api/") for f in files), (model, files)
    assert any(f.startswith("ui/") for f in users["InspectRequest"]) and any(
        f.startswith("ui/") for f in users["StitchRequest"]
    )
