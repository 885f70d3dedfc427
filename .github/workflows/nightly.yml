# Nightly: every table and figure on the embedded default with their tolerance tests, then the
# tiny real subsets (nuScenes v1.0-mini through ScenarioNet, the Argoverse 1.1 forecasting
# sample, the Argoverse 2 samples) against results/nightly/. Same as `tox -e nightly` locally.
# CSVs and PNGs are uploaded whether it passes or not.
#
# Every cached or uploaded path lies inside the workspace: actions/cache refuses paths with `..`
# (actions/cache#684) and restores only to the exact path string it saved.
name: nightly
on:
  schedule:
    - cron: "17 3 * * *"  # 03:17 UTC every day
  workflow_dispatch:

jobs:
  nightly:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    env:
      # bench.paper.nightly fails (does not skip) a missing or unverified subset when CI is set.
      CI: "true"
      # Where bench.paper.nightly reads the tiny real subsets: filled by the fetch step below.
      TRAJSET_NIGHTLY_DATA: ${{ github.workspace }}/.nightly-data
      # The run store (trained models) and the embedded dataset, kept between nights below.
      TRAJSET_BENCH_CACHE: ${{ github.workspace }}/.trajset-cache
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip
          cache-dependency-path: pyproject.toml
      # Restored before the fetch and saved after a passing job, keyed by the manifest: the first
      # night (or the first after the manifest changes) downloads the subsets and fills the cache.
      - name: Cache the tiny real subsets
        uses: actions/cache@v4
        with:
          path: ${{ github.workspace }}/.nightly-data
          key: trajset-real-subsets-${{ hashFiles('results/nightly/subsets.sha256.json') }}
          restore-keys: trajset-real-subsets-
      # `trajset-bench data subsets fetch` without the install: bench/paper/subsets.py is standard library
      # only. It skips files that already verify and downloads the rest from their pinned sources.
      # A failed download does not stop the job here: bench.paper.nightly then fails naming the subset.
      - name: Fetch the tiny real subsets (data subsets fetch)
        continue-on-error: true
        run: python -m bench.paper.subsets fetch "$TRAJSET_NIGHTLY_DATA"
      - name: Cache the run store
        uses: actions/cache@v4
        with:
          path: ${{ github.workspace }}/.trajset-cache
          key: trajset-runs-${{ hashFiles('bench/**', 'methods/**', 'adapters/**', 'baselines/**') }}
          restore-keys: trajset-runs-
      - name: Install tox
        run: python -m pip install "tox>=4"
      - name: tox -e nightly
        run: tox -e nightly
      - name: Upload the CSVs and PNGs
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-tables
          path: |
            ${{ github.workspace }}/.tox/nightly/tmp/**/*.csv
            ${{ github.workspace }}/.tox/nightly/tmp/**/*.png
          # the outputs live under .tox/, a dot-folder: upload-artifact@v4 skips those unless told
          include-hidden-files: true
          if-no-files-found: warn
