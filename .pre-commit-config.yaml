# pre-commit install: ruff lints (with safe fixes) and formats every commit, as .ci/run checks
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
