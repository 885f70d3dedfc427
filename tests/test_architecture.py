"""The shape of the house: no import cycles anywhere (imports inside functions and under
`TYPE_CHECKING` count), the import-linter contracts hold and fail when broken, at most six
loose modules at the top of `bench/`, and the public API `import bench` promises."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("bench", "adapters", "methods", "baselines")
MAX_LOOSE_MODULES = 6


def module_files(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, Path]:
    """Every module of `packages` under `root`, by dotted name (a package by its own name)."""
    out: dict[str, Path] = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def imported_names(path: Path) -> set[str]:
    """Every module name `path` imports, at any depth: `import a.b`, `from a import b` (as
    `a` and `a.b`), and `importlib.import_module("a.b")` with a literal name."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
        elif (
            isinstance(node, ast.Call)
            and getattr(node.func, "id", getattr(node.func, "attr", None)) == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            names.add(node.args[0].value)
    return names


def import_graph(root: Path, packages: Iterable[str] = PACKAGES) -> dict[str, set[str]]:
    """module -> the modules of the suite it imports (a name resolves to its longest module
    prefix: `from a.b import f` is an import of `a.b`)."""
    modules = module_files(root, packages)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for imported in imported_names(path):
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported != name:
                targets.add(imported)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan, iteratively)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph[child]))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_no_import_cycles() -> None:
    assert cycles(import_graph(REPO)) == []


def test_cycle_finder_sees_imports_in_functions_and_type_checking(tmp_path: Path) -> None:
    """The finder must see the ways cycles hide: an import inside a function, one under
    `TYPE_CHECKING`, one through `import_module`, and a cycle of three."""
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from pkg.b import g\n    return g\n")
    (package / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from pkg import a\n")
    (package / "c.py").write_text("import pkg.d\n")
    (package / "d.py").write_text("from importlib import import_module\nE = import_module('pkg.e')\n")
    (package / "e.py").write_text("from pkg.c import x\n")
    (package / "f.py").write_text("import pkg.a\n")
    assert cycles(import_graph(tmp_path, ["pkg"])) == [["pkg.a", "pkg.b"], ["pkg.c", "pkg.d", "pkg.e"]]


def test_top_of_bench_holds_at_most_six_loose_modules() -> None:
    loose = sorted(p.name for p in (REPO / "bench").glob("*.py"))
    assert len(loose) <= MAX_LOOSE_MODULES, loose


def lint_imports(root: Path) -> subprocess.CompletedProcess[str]:
    """import-linter over the checkout (or a copy of it) at `root`, with its pyproject."""
    exe = Path(sys.executable).with_name("lint-imports")
    return subprocess.run(
        [str(exe), "--no-cache", "--config", str(root / "pyproject.toml")],
        capture_output=True,
        text=True,
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": str(exe.parent)},
        check=False,
    )


def contract_names(pyproject: Path) -> list[str]:
    import tomllib

    return [c["name"] for c in tomllib.loads(pyproject.read_text())["tool"]["importlinter"]["contracts"]]


def test_import_contracts_hold() -> None:
    result = lint_imports(REPO)
    assert result.returncode == 0, result.stdout[-3000:]
    assert f"Contracts: {len(contract_names(REPO / 'pyproject.toml'))} kept, 0 broken" in result.stdout


# One import that breaks each contract, appended to a module of a copy of the checkout.
BREAKS = {
    "bench.core is numpy only": ("bench/core/errors.py", "import torch"),
    "bench.inputs is numpy only": ("bench/inputs/raster.py", "import bench.paper.specs"),
    "adapters read datasets into the schema": ("adapters/base.py", "import methods.config"),
    "methods and baselines hold no dataset code": ("methods/head.py", "import adapters.nuscenes"),
    "methods and baselines build on bench.core and bench.inputs only": (
        "baselines/physics.py",
        "import bench.datasets",
    ),
    "the top of bench is layered": ("bench/training/store.py", "import bench.evaluation.harness"),
}


def test_each_import_contract_fails_when_broken(tmp_path: Path) -> None:
    """Every contract of pyproject.toml is broken by its own import in a copy of the
    checkout, and import-linter names each one BROKEN, so none of them is vacuous."""
    names = contract_names(REPO / "pyproject.toml")
    assert sorted(BREAKS) == sorted(next(b for b in BREAKS if n.startswith(b)) for n in names)
    copy = tmp_path / "checkout"
    copy.mkdir()
    shutil.copy(REPO / "pyproject.toml", copy)
    for package in (*PACKAGES, "results"):
        shutil.copytree(REPO / package, copy / package, ignore=shutil.ignore_patterns("__pycache__", "*.csv", "*.npz"))
    for module, line in BREAKS.values():
        with (copy / module).open("a") as fh:
            fh.write(f"\n{line}  # noqa\n")
    result = lint_imports(copy)
    assert result.returncode != 0
    broken = [n for n in names if f"{n} BROKEN" in " ".join(result.stdout.split())]
    assert broken == names, result.stdout[-3000:]


@pytest.mark.parametrize(
    "name",
    ["open_dataset", "evaluate", "register", "check_method", "check_run", "build_table", "leaderboard", "compare"],
)
def test_public_api_names_are_documented_functions(name: str) -> None:
    import bench

    obj = getattr(bench, name)
    assert callable(obj) and obj.__doc__, name
    assert name in dir(bench)


def test_import_bench_loads_neither_torch_nor_the_devkits() -> None:
    code = "import sys, bench; bench.open_dataset; print(sorted(m for m in ('torch', 'nuscenes', 'av2') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, check=True).stdout
    assert out.strip() == "[]"
