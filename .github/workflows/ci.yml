# Every push and pull request: .ci/run, the local CI entry point (the README's test command
# `tox -e py`, then lint and the docs site `tox -e lint`, then the main table with its
# tolerance test `tox -e table_main`), all in one shared tox environment.
name: ci
on:
  push:
  pull_request:
  workflow_dispatch:

jobs:
  test:
    runs-on: ubuntu-latest
    timeout-minutes: 30
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: pyproject.toml
      - name: .ci/run (tox -e py, tox -e lint with mkdocs build --strict, tox -e table_main)
        env:
          CI: "true"
        run: bash .ci/run
