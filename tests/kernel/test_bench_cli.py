"""``bugbot-emu bench``: the benchmarks run from any directory, and a wrong name is an error."""

from __future__ import annotations

import os
import subprocess
import sys


def _bench(tmp_path: object, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "robot.cli", "bench", *args], cwd=str(tmp_path),
                          capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": ""})


def test_a_benchmark_runs_outside_the_source_directory(tmp_path: object) -> None:
    p = _bench(tmp_path, "kernel", "300")
    assert p.returncode == 0, p.stdout + p.stderr
    assert "ratio emu/SimPy" in p.stdout


def test_an_unknown_benchmark_is_a_clear_error(tmp_path: object) -> None:
    p = _bench(tmp_path, "nope")
    assert p.returncode == 2
    assert "unknown benchmark 'nope'; choose from kernel" in p.stderr
