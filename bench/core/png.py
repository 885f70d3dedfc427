"""PNG files the suite writes: every one carries the `Software` tag `PNG_SOFTWARE`, so a rerun
recognises a file as its own before replacing it (docs/reliability.md), and is written
atomically. The one save rule for every drawing: paper figures, table images, run plots."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Final

from bench.core.atomic import atomic_path

PNG_SOFTWARE: Final = "trajset-bench figures"  # written into every PNG, so a rerun knows the file is ours
PNG_DPI: Final = 110


def save_png(fig: Any, path: Path, *, tight: bool = True) -> Path:
    """Write the matplotlib figure `fig` to `path` atomically as a PNG tagged `PNG_SOFTWARE`
    (at `PNG_DPI`, after `tight_layout` when `tight`), close it and return `path`."""
    import matplotlib.pyplot as plt

    if tight:
        fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", dpi=PNG_DPI, metadata={"Software": PNG_SOFTWARE})
    plt.close(fig)
    return path


def is_suite_png(path: Path) -> bool:
    """Whether `path` is a PNG the suite wrote (it carries the `PNG_SOFTWARE` tag)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return head.startswith(b"\x89PNG") and PNG_SOFTWARE.encode() in head
