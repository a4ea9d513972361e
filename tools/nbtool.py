"""Write a course notebook from a compact cell list, or strip outputs from notebooks.

    python tools/nbtool.py strip notebooks/*.ipynb
"""

import json
import sys


def new_notebook(cells: list[tuple[str, str]]) -> dict:
    out = []
    for i, (kind, src) in enumerate(cells):
        src = src.strip("\n")
        cell = {"cell_type": kind, "id": f"cell-{i:02d}", "metadata": {}, "source": src.splitlines(keepends=True)}
        if kind == "code":
            cell.update(execution_count=None, outputs=[])
        out.append(cell)
    return {"cells": out, "nbformat": 4, "nbformat_minor": 5,
            "metadata": {"kernelspec": {"display_name": "Python 3", "language": "python", "name": "python3"},
                         "language_info": {"name": "python"}}}


def write(path: str, cells: list[tuple[str, str]]) -> None:
    with open(path, "w") as f:
        json.dump(new_notebook(cells), f, indent=1, ensure_ascii=False)
        f.write("\n")


def strip(path: str) -> None:
    nb = json.load(open(path))
    for c in nb["cells"]:
        if c["cell_type"] == "code":
            c["outputs"], c["execution_count"] = [], None
        c.get("metadata", {}).pop("execution", None)
    with open(path, "w") as f:
        json.dump(nb, f, indent=1, ensure_ascii=False)
        f.write("\n")


if __name__ == "__main__":
    if sys.argv[1:2] == ["strip"]:
        for p in sys.argv[2:]:
            strip(p)
