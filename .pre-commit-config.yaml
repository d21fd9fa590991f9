# Contributors: `pre-commit install` once (the dev extra brings pre-commit, ruff and mypy).
# Local hooks run the tools of the project's venv at the versions pyproject.toml pins, so a
# commit is checked exactly as `make lint` checks it, and no hook repository is downloaded.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format --check
        entry: ruff format --check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the package, as configured in pyproject.toml)
        entry: mypy
        language: system
        pass_filenames: false
        files: ^torch_arelief/.*\.py$
      - id: readme-length
        name: README within 300 lines
        entry: python -c "import sys; n = sum(1 for _ in open('README.md')); sys.exit(n > 300 and print(f'README.md has {n} lines (at most 300)') is None)"
        language: system
        pass_filenames: false
        files: ^README\.md$
