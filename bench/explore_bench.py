"""Exploration benchmark: schedules per second on the lost-update program, and PCT's hit rate.

``python bench/explore_bench.py [--runs N]`` prints:

* schedules explored per second (one core) for the zoo's lost-update program, with detectors
  off (kernel findings and the check only) and with the default detector set;
* the probability that one PCT run (depth 2) exposes the lost update, measured over N runs,
  against PCT's guaranteed lower bound ``1 / (n (k L)^(d-1))`` (:func:`emu.strategies.pct_bound`),
  and the same for Random for comparison;
* for every program of the zoo (``tests/races/zoo``), each way it is found (detectors on, and
  its symptom with detectors off): the runs pct, focus and random need to find it, median of
  10 seeds (``--zoo-seeds``), and schedules per second of its correct twin with detectors off
  and on;
* the runs PCT, focus and Random need to find a depth-3 bug among two background tasks
  (``tests/races/deep/noisy_depth3.py``), median of 10 seeds.

Goal: at least 1,000 schedules per second on one core. Speeds are per CPU second of the bench's
process (a shared machine's load changes wall time, not the work done).

Then the robot (``bench/robot_explore_bench.py``): schedules per second forked from one boot
against from scratch, 100 and 500 ms windows, detectors off and on, ``-j 1`` and ``-j 2``
(``--robot-runs``, ``--robot-scratch-runs``; ``--no-robot`` skips it).
"""

from __future__ import annotations

import argparse
import gc
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from emu.detectors import default_detectors  # noqa: E402
from emu.explore import RunSpec, explore, make_strategy  # noqa: E402
from emu.strategies import DEFAULT_MAX_DELAY_US, Perturb, pct_bound  # noqa: E402
from tests.races.deep import noisy_depth3  # noqa: E402
from tests.races.zoo import ZOO, lost_update  # noqa: E402

STRATEGIES = ("pct", "focus", "random")


def rate(spec: RunSpec, strategy: str, runs: int, k_points: int) -> tuple[float, float]:
    """(schedules per CPU second, fraction of runs that failed) for ``runs`` schedules.

    CPU seconds of this process, not wall seconds: a shared, loaded machine slows the wall
    clock by whatever else runs, not this process's work."""
    params = {"seed": 0, "depth": 2, "k": k_points, "max_delay_us": DEFAULT_MAX_DELAY_US}
    fails = 0
    t0 = time.process_time()
    for r in range(1, runs + 1):
        _, f = spec.run(make_strategy(strategy, r, **params))
        fails += f is not None
    dt = time.process_time() - t0
    return runs / dt, fails / runs


def deep_runs_to_find(budget: int, seeds: int = 10) -> None:
    """Runs each strategy needs to find the noisy depth-3 bug: the median over ``seeds``."""
    m = noisy_depth3
    print(f"noisy depth-3 bug ({m.__name__}): runs to find it, median of {seeds} seeds "
          f"(budget {budget} runs; '>' marks seeds that did not find it)")
    for strat in STRATEGIES:
        found = []
        r = None
        for seed in range(seeds):
            r = explore(m.buggy, runs=budget, strategy=strat, depth=3, seed=seed,
                        until_ms=m.UNTIL_MS, check=m.check, detectors=None,
                        minimize_failure=False)
            found.append(r.runs if r.failed else budget + 1)
        med = statistics.median(found)
        shown = " ".join(str(n) if n <= budget else f">{budget}" for n in found)
        print(f"  {strat:6s}: median {med:7.1f}   k = {r.choice_points}   [{shown}]")


def _median_runs(app: object, m: object, detectors: bool, strat: str, seeds: int,
                 budget: int) -> tuple[float, int]:
    """Median runs to find over ``seeds`` seeds (budget + 1 for a miss), and the misses."""
    found = []
    for seed in range(seeds):
        r = explore(app, runs=budget, strategy=strat, seed=seed, until_ms=m.UNTIL_MS,
                    check=getattr(m, "check", None),
                    detectors="default" if detectors else None, minimize_failure=False)
        found.append(r.runs if r.failed else budget + 1)
    return statistics.median(found), sum(1 for n in found if n > budget)


def zoo_figures(seeds: int, budget_factor: int, speed_runs: int) -> None:
    """Runs to find each zoo bug per strategy (median of ``seeds``) and the twins' speed."""
    print(f"zoo: runs to find, median of {seeds} seeds per strategy (budget {budget_factor}x "
          f"the zoo's; '(m)' = seeds that missed); the twin's schedules per CPU second (pct, "
          f"detectors off / on)")
    print(f"  {'program':18s} {'way':8s} {'kind':18s} " +
          " ".join(f"{s:>10s}" for s in STRATEGIES) + "   off/s    on/s")
    for bug in ZOO:
        m = bug.module
        ways = [("detect", bug.detect)] + ([("manifest", bug.manifest)] if bug.manifest else [])
        speed = ""
        for label, way in ways:
            cells = []
            for strat in STRATEGIES:
                med, miss = _median_runs(m.buggy, m, way.detectors, strat, seeds,
                                         way.budget * budget_factor)
                cells.append(f"{med:7.1f}" + (f"({miss})" if miss else "   "))
            if not speed:
                k0, _ = RunSpec(m.fixed, m.UNTIL_MS).run(Perturb(()))
                rates = []
                for dets in (None, default_detectors(stop="never")):
                    spec = RunSpec(m.fixed, m.UNTIL_MS, detectors=dets)
                    gc.collect()  # the previous explorations' garbage is not this figure's
                    rate(spec, "pct", 10, max(1, k0.n_choices))  # warm-up
                    rates.append(rate(spec, "pct", speed_runs, max(1, k0.n_choices))[0])
                speed = f"{rates[0]:7.0f} {rates[1]:7.0f}"
            print(f"  {bug.name if label == 'detect' else '':18s} {label:8s} {way.kind:18s} "
                  + " ".join(cells) + (f"   {speed}" if label == "detect" else ""))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3000)
    ap.add_argument("--deep-runs", type=int, default=3000,
                    help="run budget per seed for the noisy depth-3 bug")
    ap.add_argument("--zoo-seeds", type=int, default=10,
                    help="seeds per strategy for the zoo's runs to find (0 skips the zoo)")
    ap.add_argument("--zoo-budget", type=int, default=3,
                    help="run budget per seed, as a multiple of the zoo's stated budget")
    ap.add_argument("--speed-runs", type=int, default=300,
                    help="schedules per twin for the zoo's schedules/s")
    ap.add_argument("--no-robot", action="store_true", help="skip the robot figures")
    ap.add_argument("--robot-runs", type=int, default=40)
    ap.add_argument("--robot-scratch-runs", type=int, default=6)
    args = ap.parse_args(argv)
    m = lost_update
    bare = RunSpec(m.buggy, m.UNTIL_MS, check=m.check)
    k0, f0 = bare.run(Perturb(()))
    assert f0 is None, "the nominal schedule must pass"
    k_points = k0.n_choices
    n_tasks = sum(1 for t in k0.tasks if not t.is_idle)
    print(f"lost-update program: {n_tasks} tasks, k = {k_points} choice points, "
          f"{m.UNTIL_MS} ms virtual per run")
    # with every detector on, not stopping at the (immediate) race, so each run is complete
    full = RunSpec(m.buggy, m.UNTIL_MS, check=m.check, detectors=default_detectors(stop="never"))
    for label, spec in (("detectors off", bare), ("all detectors", full)):
        for strat in ("pct", "random"):
            sps, _ = rate(spec, strat, min(args.runs, 2000), k_points)
            print(f"  {label:18s} {strat:6s}: {sps:7.0f} schedules per CPU second")
    print("probability of exposing the lost update in one run (check, detectors off):")
    bound = pct_bound(n_tasks, k_points, 2, DEFAULT_MAX_DELAY_US)
    for strat in ("pct", "random"):
        _, p = rate(bare, strat, args.runs, k_points)
        extra = f"   PCT bound {bound:.5f}  (measured / bound = {p / bound:.0f}x)" \
            if strat == "pct" else ""
        print(f"  {strat:6s}: {p:.4f} ({args.runs} runs){extra}")
    print("(the race detector finds this bug in the nominal run: probability 1)")
    if args.zoo_seeds > 0:
        zoo_figures(args.zoo_seeds, args.zoo_budget, args.speed_runs)
    deep_runs_to_find(args.deep_runs)
    if not args.no_robot:
        from bench import robot_explore_bench
        robot_explore_bench.main(["--runs", str(args.robot_runs), "--scratch-runs",
                                  str(args.robot_scratch_runs)])
    return 0


if __name__ == "__main__":
    sys.exit(main())
