"""Every notebook and solutions notebook runs.

The full tier executes each one to the end (in fast mode under ``DP_LAB_FAST=1``, as CI runs it), once
a run: the site test builds its pages from the same executions. The quick tier checks what breaks a
notebook most often, in seconds: every code cell compiles, every name a cell takes from dp_lab exists,
and each notebook's set-up (its Colab cell, its imports and settings) runs in a fresh interpreter.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
ALL = sorted((ROOT / "notebooks").glob("*.ipynb")) + sorted((ROOT / "notebooks" / "solutions").glob("*.ipynb"))
IDS = [p.stem for p in ALL]


def code_cells(path: Path) -> list[str]:
    """The notebook's code cells as Python (IPython's magics and shell lines turned into calls)."""
    from IPython.core.inputtransformer2 import TransformerManager

    tm = TransformerManager()
    cells = json.loads(path.read_text())["cells"]
    return [tm.transform_cell("".join(c["source"])) for c in cells if c["cell_type"] == "code"]


def setup_cells(path: Path) -> list[str]:
    """The notebook's set-up: its code cells before the first one that imports dp_lab, and of that cell
    its leading imports, settings (``FAST = ...``, ``OUT = ...``: upper-case names) and prints, up to the
    first statement that does the notebook's work."""
    cells = code_cells(path)
    for i, src in enumerate(cells):
        tree = ast.parse(src)
        if any(isinstance(n, (ast.Import, ast.ImportFrom)) and _dp_lab_modules(n) for n in ast.walk(tree)):
            end = 0
            for stmt in tree.body:
                if not _is_setup(stmt):
                    break
                end = stmt.end_lineno
            return cells[:i] + ["\n".join(src.splitlines()[:end])]
    return cells


def _is_setup(stmt) -> bool:
    if isinstance(stmt, (ast.Import, ast.ImportFrom)):
        return True
    if isinstance(stmt, ast.Assign):
        return all(isinstance(t, ast.Name) and t.id.isupper() for t in stmt.targets)
    return isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Call) and getattr(stmt.value.func, "id", "") == "print"


def _dp_lab_modules(node) -> list[str]:
    if isinstance(node, ast.ImportFrom):
        return [node.module] if node.level == 0 and node.module and node.module.split(".")[0] == "dp_lab" else []
    return [a.name for a in node.names if a.name.split(".")[0] == "dp_lab"]


def test_there_are_notebooks_and_solutions():
    assert len([p for p in ALL if p.parent.name == "notebooks"]) >= 7
    assert len([p for p in ALL if p.parent.name == "solutions"]) >= 7


@pytest.mark.parametrize("path", ALL, ids=IDS)
def test_every_code_cell_compiles(path):
    for i, src in enumerate(code_cells(path)):
        compile(src, f"{path.name}, code cell {i + 1}", "exec")


@pytest.mark.parametrize("path", ALL, ids=IDS)
def test_every_name_a_cell_takes_from_dp_lab_exists(path):
    missing = []
    for i, src in enumerate(code_cells(path)):
        for node in ast.walk(ast.parse(src)):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for module in _dp_lab_modules(node):
                mod = importlib.import_module(module)
                for alias in node.names if isinstance(node, ast.ImportFrom) else []:
                    if not hasattr(mod, alias.name) and importlib.util.find_spec(f"{module}.{alias.name}") is None:
                        missing.append(f"cell {i + 1}: from {module} import {alias.name}")
    assert not missing, f"{path.name} imports what dp_lab does not have: {missing}"


SETUP = """\
import json, sys, traceback
failed = {}
for name, cells in json.loads(sys.stdin.read()).items():
    scope = {"__name__": "__main__"}
    for i, src in enumerate(cells):
        try:
            exec(compile(src, f"{name}, code cell {i + 1}", "exec"), scope)
        except BaseException:
            failed[name] = traceback.format_exc(limit=-3)
            break
print(json.dumps(failed))
"""


def test_each_notebooks_setup_cells_run_in_a_fresh_interpreter(tmp_path):
    """One interpreter for all (each notebook in its own namespace), in a scratch folder, fast mode."""
    cells = {p.name: setup_cells(p) for p in ALL}
    # a course notebook starts with its Colab cell, then its imports; a solutions notebook with its imports
    assert all(len(c) >= (2 if name[:2].isdigit() and "_solutions" not in name else 1) for name, c in cells.items())
    env = {**os.environ, "DP_LAB_FAST": "1", "MPLBACKEND": "Agg"}
    r = subprocess.run([sys.executable, "-c", SETUP], input=json.dumps(cells), capture_output=True, text=True,
                       cwd=tmp_path, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    failed = json.loads(r.stdout.strip().splitlines()[-1])
    assert not failed, "\n".join(f"{k}:\n{v}" for k, v in failed.items())


@pytest.mark.full
@pytest.mark.xdist_group("notebooks")   # under -n N --dist loadgroup, on the worker that builds the site from them
@pytest.mark.parametrize("path", ALL, ids=IDS)
def test_the_notebook_runs_to_the_end(path, executed_notebook):
    copy = executed_notebook(path)   # raises the cell's error if one failed
    nb = json.loads(copy.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code" and "".join(c["source"]).strip()]
    assert code and all(c["execution_count"] is not None for c in code), f"{path.name} did not run every cell"
    assert not [o for c in code for o in c["outputs"] if o["output_type"] == "error"]
