# The same gate as `make test` (ruff lint, ruff format, mypy), run with the project's own
# pinned tools from .venv (`make setup`), so no hook repository is downloaded.
#   .venv/bin/pip install pre-commit && .venv/bin/pre-commit install
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check --force-exclude
        language: system
        types: [python]
      - id: mypy
        name: mypy (mrta, plugins)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
