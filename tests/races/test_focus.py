"""PCT with focus: change points drawn (half the time) among the scheduling points before an
operation on an object two or more tasks use, so background tasks do not dilute the search."""

from __future__ import annotations

import statistics

import pytest

from emu import Kernel
from emu.explore import explore
from emu.focus import InteractionProfile
from emu.strategies import PCT, Perturb
from tests.races.deep import noisy_depth3 as deep


def _profile(app_main: object, until_ms: float) -> tuple[Kernel, InteractionProfile, list]:
    prof = InteractionProfile()
    owners: list[str] = []

    class Spy(Perturb):
        def choose(self, kind: str, n: int, task: object, index: int) -> int:
            owners.append(getattr(task, "name", None))
            return super().choose(kind, n, task, index)

    k = Kernel(strategy=Spy(()), monitors=[prof])
    k.run(app_main, until_ms=until_ms)
    return k, prof, owners


def test_focus_points_are_those_of_the_tasks_sharing_the_counter() -> None:
    k, prof, owners = _profile(deep.buggy, deep.UNTIL_MS)
    points = prof.points()
    assert points and k.n_choices > 10 * len(points)  # the noise makes most choice points
    assert {owners[i] for i in points} == {"a", "b", "c"}


def test_focus_change_points_fall_among_the_points_half_the_time() -> None:
    points = (5, 50, 500)
    hits = total = 0
    for seed in range(200):
        cps = PCT(seed, 3, k=1000, points=points).change_points
        total += len(cps)
        hits += sum(i in points for i in cps)
    assert total == 400 and 0.4 < hits / total < 0.6
    assert PCT(3, 3, k=1000).change_points == PCT(3, 3, k=1000, points=()).change_points


def test_focus_finds_the_noisy_depth3_bug() -> None:
    res = explore(deep.buggy, runs=1000, strategy="focus", depth=3, seed=0,
                  until_ms=deep.UNTIL_MS, check=deep.check, detectors=None)
    assert res.failed and res.finding.kind == "check", str(res)


def test_the_atomic_twin_stays_clean_under_focus() -> None:
    res = explore(deep.fixed, runs=300, strategy="focus", depth=3, until_ms=deep.UNTIL_MS,
                  check=deep.check, fail_on="warning")
    assert not res.failed, str(res.finding)


@pytest.mark.slow
def test_noisy_depth3_median_over_10_seeds_within_1000_runs() -> None:
    runs = []
    for seed in range(10):
        r = explore(deep.buggy, runs=1000, strategy="focus", depth=3, seed=seed,
                    until_ms=deep.UNTIL_MS, check=deep.check, detectors=None,
                    minimize_failure=False)
        runs.append(r.runs if r.failed else 10_000)
    assert statistics.median(runs) <= 1000, runs
