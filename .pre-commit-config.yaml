# pre-commit (https://pre-commit.com): `pip install pre-commit && pre-commit install` in the
# project's .venv runs what `make lint` runs before each commit, with the pinned tools of .venv.
repos:
  - repo: local
    hooks:
      - id: ruff
        name: ruff check
        entry: .venv/bin/ruff check
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format --check
        entry: .venv/bin/ruff format --check
        language: system
        types: [python]
      - id: mypy
        name: mypy (the core, strict)
        entry: make -s mypy
        language: system
        pass_filenames: false
        types: [python]
