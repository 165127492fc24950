"""emu.snapshot: a job in a forked child, and a pool of forked workers (no robot needed)."""

from __future__ import annotations

import os

import pytest

from emu.snapshot import ChildFailed, ForkPool, WorkerDied, fork_available, run_forked

pytestmark = pytest.mark.skipif(not fork_available(), reason="this platform does not fork")


def test_a_child_returns_its_value_and_leaves_the_parent_alone():
    state = {"n": 1}

    def job():
        state["n"] += 1  # the child's copy
        return state["n"], os.getpid()

    (n, pid) = run_forked(job)
    assert n == 2 and state["n"] == 1 and pid != os.getpid()


def test_a_child_that_raises_or_dies_is_reported():
    def boom():
        raise ValueError("bad")

    f = run_forked(boom)
    assert isinstance(f, ChildFailed) and "ValueError: bad" in str(f)
    f = run_forked(lambda: os._exit(7))
    assert isinstance(f, ChildFailed) and "exit status 7" in str(f)
    f = run_forked(lambda: (lambda: None))  # a value that cannot be pickled
    assert isinstance(f, ChildFailed) and "cannot send the result" in str(f)


def test_a_pool_serves_jobs_from_per_worker_state():
    with ForkPool(2, lambda: os.getpid(), lambda pid, x: (pid, x * x)) as pool:
        out = dict(pool.map_until((i, i) for i in range(8)))
    assert sorted(out) == list(range(8)) and all(v[1] == k * k for k, v in out.items())
    assert len({v[0] for v in out.values()}) <= 2


def test_a_pool_stops_handing_out_jobs_but_reports_the_running_ones():
    seen: list[int] = []
    with ForkPool(2, lambda: None, lambda _s, x: x) as pool:
        for job_id, _ in pool.map_until(((i, i) for i in range(100)),
                                        stop=lambda: len(seen) >= 3):
            seen.append(job_id)
    # two workers: when the third result arrives one job is still running, and it reports
    assert 3 <= len(seen) <= 4 and len(set(seen)) == len(seen) and max(seen) <= 4


def test_a_worker_that_dies_is_an_error_not_a_hang():
    def serve(_s, x):
        if x == 2:
            os._exit(3)
        return x

    pool = ForkPool(1, lambda: None, serve)
    try:
        with pytest.raises(WorkerDied, match="ended while running job 2"):
            list(pool.map_until((i, i) for i in range(5)))
    finally:
        pool.close()
