"""The library stays a library: no front-end imports, no prints, no exits."""

import ast
import subprocess
import sys
from pathlib import Path

LIB = Path(__file__).resolve().parents[1] / "registration"


def test_importing_registration_loads_no_front_end():
    code = (
        "import sys, registration; from registration import align, load, prepare; "
        "bad=[m for m in ('app','viser','fastapi','typer','uvicorn') if m in sys.modules or any(k.startswith(m+'.') for k in sys.modules)]; "
        "print(','.join(bad))"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "", f"registration imported: {p.stdout}"


def test_library_never_prints_exits_or_asserts():
    offenders = []
    for f in LIB.rglob("*.py"):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("print", "exit", "quit"):
                offenders.append(f"{f.name}:{node.lineno} {node.func.id}()")
            if isinstance(node, ast.Attribute) and node.attr in ("exit", "_exit") and getattr(node.value, "id", "") in ("sys", "os"):
                offenders.append(f"{f.name}:{node.lineno} {node.value.id}.{node.attr}")
            if isinstance(node, ast.Assert):
                offenders.append(f"{f.name}:{node.lineno} assert")
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                for n in names:
                    if n.split(".")[0] in ("app", "viser", "fastapi", "typer", "uvicorn"):
                        offenders.append(f"{f.name}:{node.lineno} imports {n}")
    assert not offenders, offenders


def _sources():
    root = LIB.parent
    for pkg in ("registration", "app"):
        yield from sorted((root / pkg).rglob("*.py"))


def test_modules_and_functions_stay_small():
    """Modules under 450 lines, functions under 80: one concept a module, one step a function."""
    too_big = []
    for f in _sources():
        text = f.read_text()
        n = len(text.splitlines())
        if n > 450:
            too_big.append(f"{f.relative_to(LIB.parent)}: {n} lines")
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > 80:
                too_big.append(f"{f.relative_to(LIB.parent)}:{node.lineno} {node.name}() {node.end_lineno - node.lineno + 1} lines")
    assert not too_big, too_big


def test_the_front_ends_share_one_request_model_per_job():
    """The CLI, the API and the UI build the same request models (no front end parses options itself)."""
    root = LIB.parent / "app"
    users = {m: [f.relative_to(root).as_posix() for f in root.rglob("*.py") if m in f.read_text() and f.name != "requests.py"]
             for m in ("InspectRequest", "AlignRequest", "StitchRequest")}
    for model, files in users.items():
        assert any(f.startswith("cli/") for f in files), (model, files)
        assert any(f.startswith("api/") for f in files), (model, files)
    assert any(f.startswith("ui/") for f in users["InspectRequest"]) and any(f.startswith("ui/") for f in users["StitchRequest"])
