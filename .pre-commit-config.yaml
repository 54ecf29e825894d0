# Run before each commit: `.venv/bin/pre-commit install` once (after `scripts/setup --dev`).
# Every hook is the project's own tool from .venv (language: system): nothing is downloaded,
# and the versions are those pinned in constraints.txt, the same as scripts/test runs.
repos:
  - repo: local
    hooks:
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format
        language: system
        types_or: [python, pyi]
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy
        # The packages and options of [tool.mypy] in pyproject.toml, whatever files changed.
        entry: .venv/bin/mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
        require_serial: true
