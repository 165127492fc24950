"""Robot exploration on a Ray cluster: one actor per worker, booting once, forking per schedule.

Optional: needs the ``ray`` package (the ``cluster`` extra, not installed by default). The
actors are :class:`robot.robot_explore.LocalRunner` s, so a worker on a cluster node does what a
``-j`` worker does here: boot the robot once to the window's start and run every schedule it is
given in a child forked from that state. Results come back in schedule order per actor, and
:func:`robot.robot_explore.explore_robot` picks the earliest failure as with ``-j``, so the result
does not depend on the number of actors or on which node ran what.

::

    ray start --head                     # on the head node; on the others:
    ray start --address=HEAD:6379        # then, from any node with this tree:
    bugbot-emu explore robot --cluster auto -j 16 --runs 2000

``--cluster ADDRESS`` is passed to ``ray.init(address=...)`` ("auto" joins the local node's
cluster, "local" starts a private one-machine instance). Every node needs this source tree (or
the installed package) at the same version: the actors import the firmware port themselves.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["ClusterUnavailable", "RayRunner", "ray_available"]

INSTALL_HINT = "robot exploration on a cluster needs Ray: pip install 'ray>=2.9' (extra 'cluster')"


class ClusterUnavailable(RuntimeError):
    """Ray is not installed (or cannot start)."""


def ray_available() -> bool:
    """Whether the ``ray`` package can be imported here."""
    try:
        importlib.import_module("ray")
    except ImportError:
        return False
    return True


def _ray() -> Any:
    try:
        return importlib.import_module("ray")
    except ImportError as e:
        raise ClusterUnavailable(INSTALL_HINT) from e


class RayRunner:
    """Runs robot schedules on ``workers`` Ray actors (same interface as the ``-j`` runners)."""

    def __init__(self, spec: Any, workers: int, address: str = "auto", mode: str = "fork",
                 timeout_s: float | None = None) -> None:
        ray = _ray()
        if workers < 1:
            raise ValueError(f"a cluster run needs at least one worker, not {workers}")
        if not ray.is_initialized():
            if address == "local":
                ray.init(include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=address, log_to_driver=False)
        from robot.robot_explore import LocalRunner

        @ray.remote
        class _Worker:
            def __init__(self) -> None:
                self.runner = LocalRunner(spec, mode, timeout_s)

            def run(self, job: tuple[Any, ...]) -> Any:
                return self.runner.run(job)

            def close(self) -> None:
                self.runner.close()

        self.ray = ray
        self.actors = [_Worker.remote() for _ in range(workers)]

    def run(self, job: tuple[Any, ...]) -> Any:
        return self.ray.get(self.actors[0].run.remote(job))

    def map(self, jobs: Iterable[tuple[int, tuple[Any, ...]]],
            stop: Callable[[], bool] = lambda: False) -> Iterator[tuple[int, Any]]:
        """Hand jobs to idle actors in order; yield ``(job_id, result)`` as they finish."""
        ray = self.ray
        it = iter(jobs)
        idle = list(range(len(self.actors)))
        busy: dict[Any, tuple[int, int]] = {}  # object ref -> (actor index, job id)
        exhausted = False
        while True:
            while idle and not exhausted and not stop():
                nxt = next(it, None)
                if nxt is None:
                    exhausted = True
                    break
                i = idle.pop(0)
                busy[self.actors[i].run.remote(nxt[1])] = (i, nxt[0])
            if not busy:
                return
            done, _ = ray.wait(list(busy), num_returns=1)
            for ref in done:
                i, job_id = busy.pop(ref)
                idle.append(i)
                idle.sort()
                yield job_id, ray.get(ref)

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.get(a.close.remote())
                self.ray.kill(a)
            except Exception:  # noqa: BLE001 - an actor already gone is fine
                pass
