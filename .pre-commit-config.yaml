# pre-commit install (once); the hooks run the project's own pinned tools from .venv (scripts/setup.sh
# installs them), so no hook repository is fetched.
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types: [python]
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check --fix
        language: system
        types: [python]
      - id: mypy
        name: mypy (the library's public API)
        entry: scripts/typecheck.sh
        language: system
        pass_filenames: false
        files: ^registration/
      - id: fast-tests
        name: pytest -m "not slow"
        entry: .venv/bin/python -m pytest -q -m "not slow" -x
        language: system
        pass_filenames: false
        stages: [pre-push]
