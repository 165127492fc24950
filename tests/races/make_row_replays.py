"""Write the replay files of the refuted thread-safety rows (``python -m
tests.races.make_row_replays`` from the repository root): explore, minimize, save with paths
relative to the repository."""

from __future__ import annotations

import os
from pathlib import Path

from robot.robot_explore import explore_robot, robot_detectors
from tests.races.thread_safety import ROWS

ROOT = Path(__file__).resolve().parents[2]
OUT = Path(__file__).resolve().parent / "replays"


def main() -> None:
    for name, row in ROWS.items():
        for label in row.refuted:
            t = getattr(row, label)
            res = explore_robot(t, runs=40, detectors=robot_detectors(stop="never"),
                                fail_on="failure")
            assert res.failed and res.replay is not None, res
            rep = res.replay
            rep.root = None  # run from the repository root
            if rep.scenario is not None:
                rep.scenario = os.path.relpath(rep.scenario, ROOT)
            print(name, label, rep.save(OUT / f"{name}_{label}.json"), res.finding)


if __name__ == "__main__":
    main()
