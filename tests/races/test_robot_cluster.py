"""Robot exploration on Ray (optional): a clear error without Ray; on a local Ray instance the
same result as local workers (skipped where the ``ray`` package is not installed)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from robot.cluster import INSTALL_HINT, ClusterUnavailable, ray_available
from robot.robot_explore import RobotTarget, explore_robot

ROOT = Path(__file__).resolve().parents[2]
SHORT = RobotTarget(after_ms=4000, window_ms=30, profile="shipped")


_NO_RAY = "import sys; sys.modules['ray'] = None; from robot.cli import main; sys.exit(main())"


def test_without_ray_the_cluster_is_a_clear_error(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the package were not installed
    assert not ray_available()
    with pytest.raises(ClusterUnavailable, match="needs Ray"):
        explore_robot(SHORT, runs=2, cluster="local")
    out = subprocess.run([sys.executable, "-c", _NO_RAY, "explore", "robot", "--cluster",
                          "local", "--runs", "2", "-q"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode != 0 and INSTALL_HINT in out.stderr, out.stderr


def test_a_local_ray_instance_gives_the_local_result():
    pytest.importorskip("ray")
    kw = dict(runs=6, detectors=None, keep_hashes=True)
    local = explore_robot(SHORT, jobs=2, **kw)
    ray = explore_robot(SHORT, jobs=2, cluster="local", **kw)
    assert ray.hashes == local.hashes and ray.jobs == 2
