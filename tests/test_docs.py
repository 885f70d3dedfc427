"""The README stays a few screens and the docs site stays whole (issue 20, section 2).

`mkdocs build --strict` (in `tox -e lint`) checks the site's own links and docstrings; these
checks need no mkdocs: the README's length, that every page under docs/ is in the site's
navigation (mkdocs only warns about an orphan page, and a page left out of the nav is one a
reader never finds), and that every relative link of the README names a file in the checkout
(GitHub renders the README, not mkdocs, so nothing else checks those).
"""

from __future__ import annotations

import re
from pathlib import Path

from tests.conftest import REPO

README_MAX_LINES = 300

FENCE = re.compile(r"^```.*?^```", flags=re.DOTALL | re.MULTILINE)
# [text](target) and ![alt](target), with an optional "title"; a target in <angle brackets>
# may hold spaces, a bare one ends at whitespace or the closing parenthesis.
LINK = re.compile(r"!?\[[^\]]*\]\(\s*(?:<([^>]+)>|([^)\s]+))(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|//|#)", flags=re.IGNORECASE)


def relative_links(markdown: str) -> list[str]:
    """Every relative link target of a Markdown text (code blocks skipped, fragments dropped)."""
    prose = FENCE.sub("", markdown)
    targets = (m.group(1) or m.group(2) for m in LINK.finditer(prose))
    return [t.split("#", 1)[0] for t in targets if not EXTERNAL.match(t)]


def broken_links(markdown: str, root: Path) -> list[str]:
    """The relative link targets of `markdown` that are not a file under `root`."""
    bad = []
    for target in relative_links(markdown):
        path = (root / target).resolve()
        if not path.is_file() or not path.is_relative_to(root.resolve()):
            bad.append(target)
    return bad


def nav_pages(mkdocs_yml: str) -> set[str]:
    """The pages named in the `nav:` section of an mkdocs.yml (paths relative to docs/).

    Read as text, not YAML, so the test needs no PyYAML: the nav is the block after the
    top-level `nav:` key, up to the next top-level key, and each page there ends in `.md`.
    """
    match = re.search(r"^nav:\s*\n((?:[ \t]+.*\n?|\s*\n)*)", mkdocs_yml, flags=re.MULTILINE)
    if match is None:
        return set()
    return set(re.findall(r"([\w./-]+\.md)\s*$", match.group(1), flags=re.MULTILINE))


def pages_missing_from_nav(docs: Path, mkdocs_yml: str) -> list[str]:
    """Every Markdown page under `docs` (relative path) that the nav does not name."""
    listed = nav_pages(mkdocs_yml)
    pages = sorted(str(p.relative_to(docs)) for p in docs.rglob("*.md"))
    return [p for p in pages if p not in listed]


def test_readme_is_at_most_300_lines():
    lines = (REPO / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines; the rest belongs in docs/"


def test_every_docs_page_is_in_the_nav():
    mkdocs_yml = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    assert nav_pages(mkdocs_yml), "mkdocs.yml has no nav"
    missing = pages_missing_from_nav(REPO / "docs", mkdocs_yml)
    assert not missing, f"docs pages not in mkdocs.yml's nav: {missing}"


def test_every_nav_page_exists():
    mkdocs_yml = (REPO / "mkdocs.yml").read_text(encoding="utf-8")
    absent = sorted(p for p in nav_pages(mkdocs_yml) if not (REPO / "docs" / p).is_file())
    assert not absent, f"mkdocs.yml's nav names pages that are not in docs/: {absent}"


def test_every_relative_readme_link_is_a_file_in_the_checkout():
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    assert relative_links(readme), "the README links to no file: the check would pass vacuously"
    bad = broken_links(readme, REPO)
    assert not bad, f"README.md links to files that are not in the checkout: {bad}"


# The checks themselves fail where they should.


def test_broken_links_finds_a_missing_file_an_escape_and_a_folder(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("a")
    (tmp_path / "LICENSE").write_text("l")
    text = (
        "[a](docs/a.md) [a, anchor](docs/a.md#x) ![l](LICENSE) [web](https://example.org/x.md)"
        " [self](#install) [mail](mailto:a@example.org)\n"
        "[gone](docs/gone.md) [out](../outside.md) [folder](docs)\n"
        "```bash\n[in code](not/a/link.md)\n```\n"
    )
    assert broken_links(text, tmp_path) == ["docs/gone.md", "../outside.md", "docs"]


def test_relative_links_reads_images_titles_and_angle_brackets():
    text = '![pic](results/p.png "a title") [x](<docs/a b.md>) [y]( docs/c.md )'
    assert relative_links(text) == ["results/p.png", "docs/a b.md", "docs/c.md"]


def test_pages_missing_from_nav_names_an_orphan_page(tmp_path):
    docs = tmp_path / "docs"
    (docs / "sub").mkdir(parents=True)
    for name in ("index.md", "orphan.md", "sub/deep.md"):
        (docs / name).write_text("# page\n")
    mkdocs_yml = "site_name: x\nnav:\n  - Home: index.md\n  - Part:\n      - Deep: sub/deep.md\nplugins:\n  - search\n"
    assert nav_pages(mkdocs_yml) == {"index.md", "sub/deep.md"}
    assert pages_missing_from_nav(docs, mkdocs_yml) == ["orphan.md"]
    assert pages_missing_from_nav(docs, "site_name: x\n") == ["index.md", "orphan.md", "sub/deep.md"]


def test_the_readme_python_example_runs_as_written(embedded_root):
    """The README's Python example, exactly as written, runs on the embedded dataset and
    prints a finite minADE_5 in metres."""
    import math
    import os
    import subprocess
    import sys

    blocks = re.findall(r"^```python\n(.*?)^```", (REPO / "README.md").read_text(), flags=re.DOTALL | re.MULTILINE)
    assert len(blocks) == 1, "the README holds one Python example"
    result = subprocess.run(
        [sys.executable, "-c", blocks[0]], capture_output=True, text=True, cwd=REPO, env=os.environ, check=False
    )
    assert result.returncode == 0, result.stderr[-2000:]
    value = float(result.stdout.strip().splitlines()[-1])
    assert math.isfinite(value) and 0 < value < 100
