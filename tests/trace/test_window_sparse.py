"""The busiest-window search walks the trace's activity, not its length: the same window as a
scan of every candidate start, and a damaged far-future time costs nothing."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from emu.trace.window import _STEPS, STEP_NS, WIDTH_NS, Activity, _busiest


def _dense(act: Activity, lo: int, end: int) -> int:
    """Every candidate start scored in turn (the rule as first written)."""
    first = -(-lo // STEP_NS)
    last = max((end - WIDTH_NS) // STEP_NS, 0)
    if first > last:
        first = last
    per = [act.runs.get(j, 0) + act.bus.get(j, 0) for j in range(first, last + _STEPS)]
    score = sum(per[:_STEPS])
    best, best_k, ties = score, first, 1
    for i in range(1, last - first + 1):
        score += per[i + _STEPS - 1] - per[i - 1]
        if score > best:
            best, best_k, ties = score, first + i, 1
        elif score == best and best_k + ties == first + i:
            ties += 1
    return best_k + (ties - 1) // 2


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 400), max_size=40), st.lists(st.integers(0, 400), max_size=40),
       st.integers(0, 200), st.integers(0, 450))
def test_same_window_as_scanning_every_start(runs: list[int], bus: list[int], lo_ms: int,
                                             end_ms: int) -> None:
    act = Activity()
    for ms in runs:
        act.run(ms * STEP_NS + 17)
    for ms in bus:
        act.transaction(ms * STEP_NS + 5)
    lo, end = lo_ms * STEP_NS, end_ms * STEP_NS + 300
    assert _busiest(act, lo, end)[0] == _dense(act, lo, end)


def test_a_far_future_time_costs_nothing() -> None:
    act = Activity()
    for ms in (5, 6, 7, 40):
        act.run(ms * STEP_NS)
    act.run(2**62)  # a damaged timestamp
    k, (runs, bus) = _busiest(act, 0, 2**62 + WIDTH_NS)
    assert (k, runs, bus) == (2, 3, 0)  # the middle of starts 0..5, which all hold 5-7 ms
