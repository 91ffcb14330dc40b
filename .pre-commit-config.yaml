# `pre-commit install` once; then every commit runs the project's lint (`make lint`), with the
# pinned tools of the virtual environment (`make setup`), so the hook and CI cannot disagree.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check (pinned, .venv)
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check (pinned, .venv)
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: lint-imports
        name: import-linter (the layer contract)
        entry: .venv/bin/lint-imports
        language: system
        pass_filenames: false
        types: [python]
      - id: mypy
        name: mypy (pinned; core/ and shear_env/, from pyproject.toml)
        entry: .venv/bin/mypy
        language: system
        pass_filenames: false
        types: [python]
