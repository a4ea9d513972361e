"""The quick tier's budget guard (tests/tiers.py) and the tier marks themselves."""

import doctest
import subprocess
import sys
from pathlib import Path

import tiers

ROOT = Path(__file__).resolve().parents[1]


def test_the_guard_passes_within_the_budget_and_its_slack_and_fails_past_it_naming_the_slowest():
    assert tiers.over_budget({"a": 600.0, "b": 119.0}) is None              # 719 s: within 600 s + 20%
    message = tiers.over_budget({"t::slow": 500.0, "t::mid": 200.0, "t::fast": 21.0}, show=2)
    assert message and "721 s" in message and "720 s" in message
    assert "500.0 s t::slow" in message and "200.0 s t::mid" in message and "t::fast" not in message
    assert tiers.over_budget({"a": 50.0}, budget_s=40.0, slack=0.0) is not None
    assert doctest.testmod(tiers).failed == 0


def _suite(tmp_path, **tests):
    """A small suite of its own in ``tmp_path``, run with this conftest and a budget of 0 s (any quick test is over
    it); ``tests`` are its files' sources by name. Returns ``run(*args)``, pytest's completed process."""
    (tmp_path / "conftest.py").write_text((ROOT / "tests" / "conftest.py").read_text())
    (tmp_path / "tiers.py").write_text((ROOT / "tests" / "tiers.py").read_text().replace(
        "BUDGET_S = 600.0", "BUDGET_S = 0.0"))
    for name, source in tests.items():
        (tmp_path / f"{name}.py").write_text(source)

    def run(*args):
        return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "-rN", *args],
                              capture_output=True, text=True, cwd=tmp_path, timeout=300)
    return run


def test_a_quick_run_deselects_the_full_tier_and_fails_when_over_budget(tmp_path):
    """The full test is deselected unless --full, and a budget of 0 s fails a run whose tests all passed,
    naming them."""
    run = _suite(tmp_path, test_x="import pytest\n\ndef test_quick():\n    pass\n\n"
                                  "@pytest.mark.full\ndef test_full():\n    pass\n")
    r = run(str(tmp_path))
    assert "1 passed, 1 deselected" in r.stdout, r.stdout
    assert r.returncode == 1 and "quick tier over its time budget" in r.stdout and "test_x.py::test_quick" in r.stdout
    r = run("--full", str(tmp_path))
    assert "2 passed" in r.stdout and r.returncode == 1, r.stdout   # the quick test's time still counts


def test_the_colab_like_run_is_its_own_ci_stage_outside_the_quick_tiers_budget(tmp_path):
    """The notebooks run the Colab way take 12 minutes in CI's numpy 2 runtime: a stage of their own, so a
    run of them alone must not fail the quick tier's budget; a quick test beside them still counts."""
    run = _suite(tmp_path, test_c="import pytest\n\npytestmark = pytest.mark.colab_like\n\n"
                                  "def test_notebook():\n    pass\n",
                 test_q="def test_quick():\n    pass\n")
    r = run("test_c.py")
    assert r.returncode == 0 and "1 passed" in r.stdout and "over its time budget" not in r.stdout, r.stdout
    r = run("test_c.py", "test_q.py")
    assert r.returncode == 1 and "test_q.py::test_quick" in r.stdout and "test_c.py" not in r.stdout.split(
        "over its time budget")[-1], r.stdout
    # and every test of the file CI's Colab-like stage runs carries the mark
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-q", "--collect-only",
                        "-m", "not colab_like", str(ROOT / "tests" / "test_colab_like.py")],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert "no tests collected" in r.stdout and "deselected" in r.stdout, r.stdout
