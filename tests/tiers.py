"""The two test tiers, and the quick tier's time budget.

    pytest            the quick tier: the library's logic, each command once, every notebook's set-up
                      cells and imports (10 minutes or less on a quiet 2-core machine, fast mode)
    pytest --full     both tiers: the quick one, then what is marked ``@pytest.mark.full``: every notebook
                      and solution executed in fast mode, the site in Chromium, signals and races, the
                      replays of every shipped checkpoint, the end-to-end study runs

A test goes in the full tier when it is slow *and* what it checks is checked more cheaply, at least in
part, by a quick test (a notebook's imports and set-up cells, one checkpoint's replay, a command's run
on the smallest input). Nothing is dropped: ``.ci/run`` runs both tiers.

The budget: when the quick tier's durations (set-up, call and tear-down, summed from the run's own
reports) exceed :data:`BUDGET_S` by more than :data:`SLACK`, the run fails and names the slowest tests,
so the tier cannot grow past what a contributor will run before each commit. The notebooks run the
Colab way (``tests/test_colab_like.py``, marked ``colab_like``) are not the quick tier: they run only in
a Colab-like runtime, as a CI stage of their own whose time ``.ci/run`` prints, so they don't count.
"""

from __future__ import annotations

BUDGET_S = 600.0   # the quick tier's target on a quiet 2-core machine, fast mode
SLACK = 0.20       # how far past it a run may go before it fails (machines and hours differ)


def over_budget(durations: dict[str, float], budget_s: float = BUDGET_S, slack: float = SLACK,
                show: int = 10) -> str | None:
    """None if the summed ``durations`` ({test id: seconds}) are within ``budget_s * (1 + slack)``,
    else the message that fails the run: the total, the limit and the ``show`` slowest tests.

    >>> over_budget({"a": 500.0, "b": 100.0}) is None
    True
    >>> print(over_budget({"a": 700.0, "b": 100.0}, show=1))  # doctest: +NORMALIZE_WHITESPACE
    the quick tier took 800 s of tests, over its budget of 600 s + 20% = 720 s; the slowest: 700.0 s a
    (move a slow test to the full tier with @pytest.mark.full, or make it cheaper)
    """
    total = sum(durations.values())
    limit = budget_s * (1 + slack)
    if total <= limit:
        return None
    slowest = sorted(durations.items(), key=lambda kv: -kv[1])[:show]
    names = ", ".join(f"{s:.1f} s {name}" for name, s in slowest)
    return (f"the quick tier took {total:.0f} s of tests, over its budget of {budget_s:.0f} s + {slack:.0%} = "
            f"{limit:.0f} s; the slowest: {names}\n(move a slow test to the full tier with @pytest.mark.full, "
            "or make it cheaper)")
