"""Every exercise a notebook sets states its outcome as a range, and its solution checks it.

The ranges live in one table, ``dp_lab.course.exercises.EXERCISES``. This file checks that the table and
the notebooks agree: each notebook ends with 3-5 exercises and a questionnaire, states each of its
exercises' ranges word for word (``exercises.stated(id)``), and its solutions notebook checks every
one with ``exercises.check(id, ...)``. The solutions notebooks themselves run in the full tier (in fast
mode in CI), where a ``check`` outside its range fails the run.
"""

import json
import re
from pathlib import Path

import pytest

from dp_lab.course import exercises

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))


def text(path: Path, kind: str) -> str:
    return "\n".join("".join(c["source"]) for c in json.loads(path.read_text())["cells"] if c["cell_type"] == kind)


def ids_of(number: str) -> list[str]:
    return sorted(i for i in exercises.EXERCISES if i.startswith(number + "."))


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_each_notebook_ends_with_exercises_and_questions(path):
    ids = ids_of(path.name[:2])
    assert 3 <= len(ids) <= 5, f"{path.name}: {len(ids)} exercises registered in dp_lab/course/exercises.py, want 3-5"
    md = text(path, "markdown")
    flat = " ".join(md.split())   # markdown wraps lines where it likes; the rendered text is what counts
    heading = next((h for h in ("## Questions", "## Questionnaire") if h in md), None)
    assert "## Exercises" in md and heading, f"{path.name} needs '## Exercises' and '## Questions'"
    questions = re.findall(r"^\d+\. ", md.split(heading, 1)[1], flags=re.M)
    assert len(questions) >= 5, f"{path.name}: {len(questions)} questions, want at least 5"
    for i in ids:
        assert exercises.stated(i) in flat, f"{path.name} must state exercise {i}'s range as '{exercises.stated(i)}'"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_each_solution_checks_its_exercise(path):
    sol = ROOT / "notebooks" / "solutions" / f"{path.name[:2]}_solutions.ipynb"
    assert sol.exists(), f"{path.name} has no solutions notebook {sol.relative_to(ROOT)}"
    src = text(sol, "code")
    for i in ids_of(path.name[:2]):
        assert re.search(rf"exercises\.check\(\s*\"{re.escape(i)}\"", src), f"{sol.name} never checks exercise {i}"
    assert "## Answers" in text(sol, "markdown"), f"{sol.name} needs the questionnaire's answers"


def test_check_passes_inside_the_range_and_fails_outside(capsys):
    e = exercises.Exercise("99.1", "a test quantity", 0.25, 0.5, "x")
    exercises.EXERCISES[e.id] = e
    try:
        assert exercises.stated("99.1") == "between 0.25x and 0.5x"
        assert exercises.check("99.1", 0.3) == 0.3 and "as stated" in capsys.readouterr().out
        for bad in (0.2, 0.51, float("nan")):
            with pytest.raises(AssertionError, match="outside the stated range"):
                exercises.check("99.1", bad)
        with pytest.raises(KeyError, match="no exercise"):
            exercises.check("99.9", 1.0)
        with pytest.raises(ValueError, match="registered twice"):
            exercises.register(e)
        with pytest.raises(ValueError, match="not a range"):
            exercises.Exercise("99.2", "backwards", 1.0, 0.0)
    finally:
        del exercises.EXERCISES["99.1"]


def test_every_range_discriminates_a_wrong_prediction_from_the_outcome():
    """Issue 29: a range that holds the misconception's prediction can't tell a learner they were wrong.
    Each exercise names what that learner would predict (``wrong``), and the table refuses a range that
    holds it."""
    missing = [e.id for e in exercises.EXERCISES.values() if not e.wrong]
    assert missing == [], f"exercises without a wrong prediction named: {missing}"
    with pytest.raises(ValueError, match=r"wrong prediction\(s\) \[10\] lie inside"):
        exercises.Exercise("99.3", "one DDIM step, speed-up", 4, 12, "x", wrong=(10,))
    # the flagged ones (issue 29), against the predictions the issue named
    assert exercises.EXERCISES["04.2"].hi < 10     # Q6: "why is one step not ten times faster"
    assert exercises.EXERCISES["01.3"].lo > 59     # a fair coin per run: the majority of 20 tosses, ~59%
