"""The table picture: its cells come from the CSV (and the paper's value where it has one),
and the PNG is written atomically."""

from __future__ import annotations

from pathlib import Path

from bench.paper.drawing import table_cells, write_table_image
from bench.paper.specs import MAIN
from bench.paper.tables import RESULTS_DIR, read_csv

GOLDEN = RESULTS_DIR / "embedded" / "table_main.csv"


def test_cells_are_the_csv_values_with_the_paper_in_brackets():
    rows = [
        {"label": "CV", "dataset": "argoverse1", "data": "real", "split": "val", "set_size": "", "minADE5": "1.7100"},
        {"label": "CV", "dataset": "nuscenes", "data": "real", "split": "val", "set_size": "", "minADE5": "4.6100"},
    ]
    blocks = table_cells(rows, ["minADE5"], {("CV", "argoverse1", "minADE5"): 1.71})
    assert blocks == {
        "argoverse1 (real val)": [["CV", "", "1.7100 (1.71)"]],
        "nuscenes (real val)": [["CV", "", "4.6100"]],
    }


def test_main_table_picture_from_the_golden_csv(tmp_path: Path):
    import matplotlib.image

    rows = read_csv(GOLDEN)
    out = write_table_image(tmp_path / "main.png", "main", rows, [c for c, _ in MAIN.metrics])
    image = matplotlib.image.imread(out)
    assert image.shape[0] > 300 and image.shape[1] > 600
    assert [p.name for p in tmp_path.iterdir()] == ["main.png"]  # no temporary file left
