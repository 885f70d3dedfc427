"""Goldens change only on purpose (issue 18, section 1).

Every command writes by default into one output folder, `$TRAJSET_BENCH_OUT`, else
`./trajset-out/<command>/` (gitignored); an `--out` inside `results/` is refused, and only
`--update-goldens` rewrites a stored golden, saying which. The README's commands are run in
a git checkout copied into a temporary folder and leave `git status --porcelain` empty.
"""

from __future__ import annotations

import hashlib
import os
import re
import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from bench.cli.main import main
from bench.leaderboards import boards as leaderboards
from bench.paper import tables
from bench.paper.figures import compare_figure, read_figure_csv
from bench.paper.specs import SETS, TABLES
from bench.paper.tables import RESULTS_DIR, read_csv
from tests.conftest import REPO


def _tree_hash(folder: Path) -> dict[str, str]:
    """sha256 of every file under `folder`, by relative path."""
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and "__pycache__" not in p.parts
    }


@pytest.fixture
def cwd(tmp_path, monkeypatch, embedded_root):
    """An empty working folder as the current one, without `$TRAJSET_BENCH_OUT`."""
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.delenv("TRAJSET_BENCH_OUT", raising=False)
    return work


@pytest.fixture
def stored(tmp_path, monkeypatch):
    """A copy of the stored results that the CLI takes for `results/` (the real one is never written)."""
    copy = tmp_path / "results"
    shutil.copytree(RESULTS_DIR, copy, ignore=shutil.ignore_patterns("figures", "__pycache__"))
    monkeypatch.setattr(tables, "RESULTS_DIR", copy)
    monkeypatch.setattr(leaderboards, "RESULTS_DIR", copy)
    return copy


def test_table_without_out_writes_into_trajset_out_and_leaves_results_unchanged(cwd, capsys):
    before = _tree_hash(RESULTS_DIR)
    assert main(["table", "test", "--methods", "cv"]) == 0
    assert _tree_hash(RESULTS_DIR) == before, "table without --out changed results/"
    folder = cwd / "trajset-out" / "table"
    assert [r["method"] for r in read_csv(folder / "table_test.csv")] == ["cv"]
    assert (folder / "table_test.png").is_file()
    assert [p.name for p in cwd.iterdir()] == ["trajset-out"]
    assert f"wrote {Path('trajset-out') / 'table' / 'table_test.csv'}" in capsys.readouterr().err


def test_trajset_bench_out_moves_the_default(cwd, tmp_path, monkeypatch):
    monkeypatch.setenv("TRAJSET_BENCH_OUT", str(tmp_path / "elsewhere"))
    assert main(["table", "test", "--methods", "cv"]) == 0
    assert (tmp_path / "elsewhere" / "table" / "table_test.csv").is_file()
    assert not any(cwd.iterdir())


def test_compare_without_out_writes_into_trajset_out(cwd):
    before = _tree_hash(RESULTS_DIR)
    assert main(["compare", "--method", "cv", "--table", "main", "--datasets", "argoverse1"]) == 0
    assert _tree_hash(RESULTS_DIR) == before
    folder = cwd / "trajset-out" / "compare"
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == [
        "compare_table_main.csv",
        "compare_table_main.md",
        "compare_table_main.png",
    ]
    assert [p.name for p in cwd.iterdir()] == ["trajset-out"]


def test_train_without_out_writes_its_run_into_trajset_out(cwd):
    before = _tree_hash(RESULTS_DIR)
    assert main(["train", "--config", "covernet_cpu", "--epochs", "1", "--json"]) == 0
    assert _tree_hash(RESULTS_DIR) == before
    run = cwd / "trajset-out" / "train" / "covernet_cpu-argoverse1-seed0"
    assert (run / "final.pt").is_file() and (run / "config.json").is_file()
    assert [p.name for p in cwd.iterdir()] == ["trajset-out"]


def test_leaderboard_build_without_out_writes_into_trajset_out(cwd, capsys):
    before = _tree_hash(RESULTS_DIR)
    assert main(["leaderboard", "build", "main"]) == 0
    assert _tree_hash(RESULTS_DIR) == before
    built = cwd / "trajset-out" / "leaderboard" / "table_main.csv"
    # built from the stored CSVs, keeping the stored board's real rows: the stored board itself
    assert built.read_text() == (RESULTS_DIR / "leaderboards" / "table_main.csv").read_text()


def _inside_results(argv: list[str]) -> list[str]:
    return [a.replace("RESULTS", str(RESULTS_DIR)) for a in argv]


@pytest.mark.parametrize(
    "argv",
    [
        ["table", "test", "--methods", "cv", "--out", "RESULTS/embedded"],
        ["table", "test", "--methods", "cv", "--out", "RESULTS"],
        ["table", "sets", "--out", "RESULTS/figures"],
        ["compare", "--method", "cv", "--table", "main", "--out", "RESULTS/compare"],
        ["train", "--config", "covernet_cpu", "--epochs", "1", "--out", "RESULTS/runs/x"],
        ["leaderboard", "build", "main", "--out", "RESULTS/leaderboards"],
    ],
    ids=["table-embedded", "table-results", "figure", "compare", "train", "leaderboard"],
)
def test_an_out_inside_results_is_refused_on_one_line(argv, cwd, capsys):
    before = _tree_hash(RESULTS_DIR)
    assert main(_inside_results(argv)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "stored results" in err[0] and "--update-goldens" in err[0], err
    assert _tree_hash(RESULTS_DIR) == before
    assert not any(cwd.iterdir())


def test_update_goldens_rewrites_the_golden_and_says_so(cwd, stored, capsys):
    """`table sets --update-goldens` (no training: the sets are built from the futures)."""
    real_before = _tree_hash(RESULTS_DIR)
    golden = stored / "embedded" / "fig_sets.csv"
    original = read_figure_csv(golden)
    golden.write_text("".join(golden.read_text().splitlines(keepends=True)[:3]))  # a cut golden
    assert main(["table", "sets", "--update-goldens"]) == 0
    assert f"rewrote the golden {golden}" in capsys.readouterr().err
    rewritten = read_figure_csv(golden)
    assert not compare_figure(rewritten, original, SETS)  # the whole figure again
    assert {r["data"] for r in rewritten} == {"embedded"} and len({r["data_id"] for r in rewritten}) == 1
    assert golden.read_text() == (cwd / "trajset-out" / "table" / "fig_sets.csv").read_text()
    assert main(["table", "sets", "--update-goldens"]) == 0
    assert f"golden {golden}: unchanged" in capsys.readouterr().err
    assert _tree_hash(RESULTS_DIR) == real_before


def test_leaderboard_update_goldens_rewrites_the_stored_boards(cwd, stored, capsys):
    board = stored / "leaderboards" / "table_test.csv"
    kept = board.read_text()
    board.write_text(kept.replace("computed by trajset-bench", "stale", 1))
    assert main(["leaderboard", "build", "test", "--update-goldens"]) == 0
    assert f"rewrote the golden {board}" in capsys.readouterr().err
    assert board.read_text() == kept
    assert main(["leaderboard", "build", "test", "--update-goldens"]) == 0
    assert f"golden {board}: unchanged" in capsys.readouterr().err
    assert not any(cwd.iterdir())


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["table", "test", "--methods", "cv"], "drop --methods"),
        (["table", "main", "--datasets", "argoverse1"], "drop --datasets"),
        (["table", "sets", "--split", "argoverse1=val"], "drop --split"),
        (["table", "main", "--profile", "paper"], "paper profile has none"),
        (["table", "test", "--dataroot", "argoverse1=EMBEDDED/argoverse1"], "python -m bench.paper.nightly"),
        (["table", "sets", "--dataroot", "argoverse1=EMBEDDED/argoverse1"], "python -m bench.paper.nightly"),
        (["leaderboard", "build", "main", "--out", "boards"], "drop --out"),
        (["table", "main"], "needs at least 5 seeds"),
        (["table", "main", "--seeds", "0", "1", "2", "3", "4", "--override", "epochs=1"], "drop --override"),
    ],
    ids=[
        "methods",
        "datasets",
        "split",
        "paper",
        "real-table",
        "real-figure",
        "leaderboard-out",
        "one-seed",
        "override",
    ],
)
def test_update_goldens_refuses_what_has_no_golden(argv, needle, cwd, stored, embedded_root, capsys):
    before = _tree_hash(stored)
    argv = [a.replace("EMBEDDED", str(embedded_root)) for a in argv]
    assert main([*argv, "--update-goldens"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err
    assert _tree_hash(stored) == before and not any(cwd.iterdir())


# The README's commands, run from a git checkout.


def readme_commands() -> list[str]:
    """Every command line of the bash blocks of the README and the docs pages (where the
    README's longer material lives), continuations joined, comments dropped."""
    pages = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
    text = "\n".join(page.read_text(encoding="utf-8") for page in pages)
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL):
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words:
                lines.append(shlex.join(words))
    return lines


OUTPUT_FLAGS = ("--out", "--write-submission")


def test_readme_commands_name_their_outputs_outside_the_checkout_or_in_trajset_out():
    """A README command that names an output names one under trajset-out/ or an absolute
    path (a folder the reader chooses), never a file in the checkout."""
    bad = []
    for line in readme_commands():
        words = shlex.split(line)
        outputs = [words[i + 1] for i, w in enumerate(words[:-1]) if w in OUTPUT_FLAGS]
        outputs += [words[i + 1] for i, w in enumerate(words[:-1]) if w == ">"]
        for out in outputs:
            if not (out.startswith(("/", "$", "trajset-out/")) or out == "trajset-out"):
                bad.append(f"{line}: writes {out}")
    assert not bad, "\n".join(bad)


# Commands the checkout test cannot run: data that is not here (../shared/data is, for the
# realdata test), multi-process launchers, interrupted runs.
UNAVAILABLE = re.compile(
    r"(?<!\.\./shared)/data/|/tmp/scale|my_preds\.json|resnet50-imagenet|--resume|\$I\b|^torchrun|^pip |^tox "
)
# Commands that train models (minutes): run only with TRAJSET_SLOW=1 (nightly), with one
# epoch, and tables with their baseline rows, since only where they write is under test.
TRAINS = re.compile(r"\btrain\b|--run\b|compare --method soft_cover|^trajset-bench table (?!--list)\w+(?!.*--methods)")


def _runnable(line: str, slow: bool) -> list[str] | None:
    """The CLI argv of a README line that this test runs, or None."""
    if UNAVAILABLE.search(line) or not line.startswith("trajset-bench "):
        return None
    trains = bool(TRAINS.search(line))
    if trains and not slow:
        return None
    argv = shlex.split(line)[1:]
    if trains and "train" in argv:
        argv += ["--epochs", "1"]
    if trains and argv[0] == "table" and argv[1] in TABLES:
        argv += ["--methods", "cv"]
    return argv


@pytest.fixture
def checkout(tmp_path, monkeypatch, embedded_root):
    """The working tree's files (tracked and new, not ignored) as a fresh git checkout; the CLI
    takes its `results/` for the stored one."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=REPO,
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip(f"{REPO} is not a git checkout")
    root = tmp_path / "checkout"
    for name in filter(None, listed.decode().split("\0")):
        source = REPO / name
        if source.is_file():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, root / name)
    git = ["git", "-c", "user.name=t", "-c", "user.email=t@example.invalid", "-c", "commit.gpgsign=false"]
    for args in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "checkout"]):
        subprocess.run([*git, *args], cwd=root, check=True, capture_output=True)
    monkeypatch.chdir(root)
    monkeypatch.delenv("TRAJSET_BENCH_OUT", raising=False)
    monkeypatch.setattr(tables, "RESULTS_DIR", root / "results")
    monkeypatch.setattr(leaderboards, "RESULTS_DIR", root / "results")
    return root


def _status(root: Path) -> str:
    return subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all"], cwd=root, capture_output=True, text=True, check=True
    ).stdout


def _run_readme_commands(checkout: Path, tmp_path: Path, capsys, *, slow: bool, real: bool) -> list[str]:
    """Run each runnable README command that reads `../shared/` (`real`) or none that does, in
    order, in the checkout: exit 0 and `git status --porcelain` empty after it. Returns them."""
    ran = []
    for line in readme_commands():
        argv = _runnable(line, slow)
        if argv is None or ("../shared/" in line) != real:
            continue
        argv = [a.replace("/tmp/", f"{tmp_path}/") if a.startswith("/tmp/") else a for a in argv]
        code = main(argv)
        _, err = capsys.readouterr()
        assert code == 0, f"{line}: exit {code}: {err[-500:]}"
        status = _status(checkout)
        assert not status, f"{line} changed the checkout:\n{status}"
        ran.append(line)
    return ran


def test_readme_commands_leave_the_checkout_clean(checkout, tmp_path, capsys):
    """Each runnable README command on no real data, in order, in the checkout: exit 0 and `git
    status --porcelain` empty after it (TRAJSET_SLOW=1 adds the ones that train)."""
    slow = os.environ.get("TRAJSET_SLOW") == "1"
    ran = _run_readme_commands(checkout, tmp_path, capsys, slow=slow, real=False)
    assert any("--write-submission" in line for line in ran) and any("table --list" in line for line in ran)
    assert not slow or any(line.startswith("trajset-bench train") for line in ran)
    assert (checkout / "trajset-out").is_dir()


@pytest.mark.realdata
def test_readme_commands_on_the_shared_data_leave_the_checkout_clean(checkout, shared_data, tmp_path, capsys):
    """The same for the README commands that read `../shared/data`, found beside the checkout
    as beside the real one."""
    (tmp_path / "shared").mkdir()
    (tmp_path / "shared" / "data").symlink_to(shared_data)
    ran = _run_readme_commands(checkout, tmp_path, capsys, slow=os.environ.get("TRAJSET_SLOW") == "1", real=True)
    assert ran, "no runnable README command reads ../shared/data any more: this test checks none"
