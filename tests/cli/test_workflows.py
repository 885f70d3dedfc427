"""The GitHub workflows' paths: none climbs out of the workspace with `..` (actions/cache refuses
such paths, actions/cache#684), and the nightly job fetches, caches and reads the real subsets
from one folder inside it.

PyYAML is not a dependency of the suite, so the checks read the files as text (the value after
`key:` on its line, and the lines of a `key: |` block); where PyYAML is installed, the parsed
nightly workflow is checked as well.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bench.paper.subsets import MANIFEST

REPO = Path(__file__).resolve().parents[2]
WORKFLOWS = sorted((REPO / ".github" / "workflows").glob("*.yml"))
NIGHTLY = REPO / ".github" / "workflows" / "nightly.yml"
PATH_KEYS = ("path", "cache-dependency-path", "working-directory")


def _uncommented(text: str) -> list[str]:
    """The lines without their `# ...` comments (a `#` at the start or after a space)."""
    return [re.sub(r"(^|\s)#.*$", "", line).rstrip() for line in text.splitlines()]


def path_values(text: str) -> list[str]:
    """Every value of a path key (`path: X`, or each line of a `path: |` block) and of an
    environment variable whose name says it holds a path or folder (`*_DATA`, `*_CACHE`, `*_DIR`)."""
    values: list[str] = []
    lines = _uncommented(text)
    key = re.compile(r"^(\s*)(?:- )?([A-Za-z_][\w-]*):\s*(.*)$")
    i = 0
    while i < len(lines):
        m = key.match(lines[i])
        i += 1
        if not m:
            continue
        indent, name, value = len(m.group(1)), m.group(2), m.group(3).strip()
        if name not in PATH_KEYS and not re.search(r"_(DATA|CACHE|DIR|PATH|OUT)$", name):
            continue
        if value in ("|", ">", "|-", ">-"):
            while i < len(lines) and (not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > indent):
                if lines[i].strip():
                    values.append(lines[i].strip())
                i += 1
        elif value:
            values.append(value.strip("\"'"))
    return values


def test_the_path_reader_sees_a_dotdot_path():
    text = "env:\n  X_DATA: ${{ github.workspace }}/../shared\nsteps:\n  - with:\n      path: |\n        a/b\n        ../c\n"
    assert path_values(text) == ["${{ github.workspace }}/../shared", "a/b", "../c"]


@pytest.mark.parametrize("workflow", WORKFLOWS, ids=lambda p: p.name)
def test_no_workflow_path_climbs_out_of_the_workspace(workflow: Path):
    values = path_values(workflow.read_text())
    assert values, f"{workflow.name}: no path values found (the reader missed them)"
    bad = [v for v in values if ".." in Path(v.replace("${{ github.workspace }}", "W")).parts]
    assert not bad, f"{workflow.name}: paths with '..': {bad}"


def test_the_nightly_caches_fetches_and_reads_one_data_folder():
    text = NIGHTLY.read_text()
    lines = _uncommented(text)
    data = "${{ github.workspace }}/.nightly-data"
    assert f"      TRAJSET_NIGHTLY_DATA: {data}" in lines
    assert '      CI: "true"' in lines
    manifest = MANIFEST.relative_to(REPO).as_posix()
    assert f"          key: trajset-real-subsets-${{{{ hashFiles('{manifest}') }}}}" in lines
    cache_step = lines.index("      - name: Cache the tiny real subsets")
    fetch_step = next(i for i, line in enumerate(lines) if "bench.paper.subsets fetch" in line)
    nightly_step = lines.index("        run: tox -e nightly")
    # actions/cache (not restore-only) saves after the job, so the first night fills the cache.
    assert (
        lines[cache_step + 1] == "        uses: actions/cache@v4" and lines[cache_step + 3] == f"          path: {data}"
    )
    assert cache_step < fetch_step < nightly_step
    assert lines[fetch_step].strip() == 'run: python -m bench.paper.subsets fetch "$TRAJSET_NIGHTLY_DATA"'


def test_the_parsed_nightly_workflow_if_pyyaml_is_installed():
    yaml = pytest.importorskip("yaml")  # PyYAML is optional: no dependency of the project or its test extra
    job = yaml.safe_load(NIGHTLY.read_text())["jobs"]["nightly"]
    caches = [s["with"]["path"] for s in job["steps"] if str(s.get("uses", "")).startswith("actions/cache")]
    assert job["env"]["TRAJSET_NIGHTLY_DATA"] in caches
    assert all(".." not in Path(p).parts for p in [*caches, *job["env"].values()])
