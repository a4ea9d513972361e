"""Course conventions every notebook keeps (tests/test_notebooks.py runs them; this checks how they are committed)."""

import json
from pathlib import Path

import pytest

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
SOLUTIONS = sorted((Path(__file__).resolve().parents[1] / "notebooks" / "solutions").glob("*.ipynb"))
README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def test_there_are_notebooks():
    assert NOTEBOOKS, "no notebooks found under notebooks/"


@pytest.mark.parametrize("path", NOTEBOOKS + SOLUTIONS, ids=lambda p: p.name)
def test_committed_without_outputs(path):
    nb = json.loads(path.read_text())
    dirty = [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
             and (c.get("outputs") or c.get("execution_count") is not None)]
    assert not dirty, f"{path.name}: cells {dirty} have outputs; run `python tools/nbtool.py strip {path}`"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_title_colab_cell_and_badge(path):
    nb = json.loads(path.read_text())
    cells = nb["cells"]
    assert path.name[:2].isdigit(), "notebooks are numbered 01_..."
    assert cells[0]["cell_type"] == "markdown" and "".join(cells[0]["source"]).startswith("# ")
    colab = "".join(cells[1]["source"])
    assert '"google.colab" in sys.modules' in colab, "the second cell installs the course only on Colab"
    assert "&> /dev/null" not in colab and "-q" not in colab.split(), "let install failures show"
    assert "==" in colab, "the Colab install is pinned"
    assert f"notebooks/{path.name}" in README, f"README needs a Colab badge for {path.name}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_fast_mode_from_the_environment_only(path):
    src = "".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"])
    assert "get_ipython" not in src, "don't detect notebooks; read DP_LAB_FAST through dp_lab.FAST"
