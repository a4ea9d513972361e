"""What a notebook or page says, read as a learner reads it, for tests that hold its claims to the shipped JSON."""

import json
from pathlib import Path


def text_of(path: Path) -> str:
    """A notebook's markdown cells, or a page's text, with its whitespace folded (lines wrap where they like)."""
    if path.suffix == ".ipynb":
        nb = json.loads(path.read_text())
        return " ".join(" ".join("".join(c["source"]) for c in nb["cells"] if c["cell_type"] == "markdown").split())
    return " ".join(path.read_text().split())


def says(path: Path, claims) -> None:
    """Every one of ``claims`` stands in ``path``'s text."""
    text = text_of(path)
    for said in claims:
        assert said in text, f"{path.name} should say: {said}"


def apart(a: dict, b: dict) -> bool:
    """Whether two results' 95% intervals (``ci95``) separate."""
    return a["ci95"][1] < b["ci95"][0] or b["ci95"][1] < a["ci95"][0]
