"""Every notebook, the Colab way: a runtime with numpy 2 and Colab's stack already imported, a
``google.colab`` module, the notebook's real first cell cloning the course from the address in its
``REPO`` line (set, as ``tools/set_repo.py`` would, to this checkout) and installing it with
``tools/colab_install.py``; then the rest of the notebook in fast mode.

It needs such a runtime, so it runs only with ``DP_LAB_COLAB_LIKE=1``: ``.ci/run`` builds one (a venv
with numpy 2) and runs it there. The clone is of this checkout's HEAD commit, so commit first.
"""

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
COLAB = """\
# what a Colab runtime has before the first cell runs: google.colab, and its scientific stack imported
import sys, types
sys.modules["google.colab"] = types.ModuleType("google.colab")
import numpy, scipy, matplotlib, torch, PIL
assert int(numpy.__version__.split(".")[0]) >= 2, numpy.__version__
"""

pytestmark = [pytest.mark.colab_like, pytest.mark.skipif(os.environ.get("DP_LAB_COLAB_LIKE") != "1",
                                reason="needs a Colab-like runtime (numpy 2): .ci/run sets DP_LAB_COLAB_LIKE=1 in one")]


@pytest.mark.parametrize("nb", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_from_its_own_first_cell(nb, tmp_path_factory):
    import nbformat
    from nbclient import NotebookClient

    sys.path.insert(0, str(ROOT / "tools"))
    import set_repo

    work = tmp_path_factory.getbasetemp() / "colab"   # one clone for all notebooks, as on one runtime
    work.mkdir(exist_ok=True)
    book = nbformat.reads(nb.read_text(), as_version=4)
    first = next(c for c in book.cells if c.cell_type == "code")
    assert "colab_install.py" in first.source and 'REPO = "' in first.source
    first.source = set_repo.CELL.sub(f'REPO = "{ROOT.as_uri()}"', first.source)   # this checkout, via REPO
    book.cells.insert(0, nbformat.v4.new_code_cell(COLAB))
    book.cells.append(nbformat.v4.new_code_cell("import dp_lab, numpy; print('RAN ON', dp_lab.__file__, numpy.__version__)"))
    os.environ.update(DP_LAB_CLONE=str(work / "dp-lab"), DP_LAB_FAST="1")
    NotebookClient(book, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(work)}}).execute()
    outputs = [o for c in book.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    ran = "".join(o.get("text", "") for o in book.cells[-1].outputs)
    # the notebook ran on the course its first cell cloned and installed, with numpy 2
    assert f"RAN ON {work / 'dp-lab' / 'dp_lab' / '__init__.py'} 2." in ran, ran
