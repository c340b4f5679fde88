# `pip install -e ".[lint]" pre-commit && pre-commit install`: every commit then runs what CI runs
# (.ci/run) with the pinned tools of the lint extra.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --fix
        language: system
        types: [python]
      - id: ruff-format
        name: ruff format
        entry: ruff format
        language: system
        types: [python]
      - id: mypy
        name: mypy (src/)
        entry: mypy
        language: system
        types: [python]
        pass_filenames: false
