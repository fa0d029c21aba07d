# pre-commit install: ruff's lint (applying its safe fixes) and its formatter on each commit, the
# same ruff as the lint extra (pip install -e '.[lint]') and .ci/run use; the settings are
# pyproject.toml's [tool.ruff]. Keep rev equal to the lint extra's ruff pin. (ruff-check is the
# hook ruff-pre-commit has called `ruff` before 0.12; `ruff` is still accepted as its alias.)
repos:
  - repo: https://github.com/astral-sh/ruff-pre-commit
    rev: v0.17.7
    hooks:
      - id: ruff-check
        args: [--fix]
      - id: ruff-format
