"""Same run -> byte-identical trace files, whatever the process's string-hash seed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _trace(out: Path, hashseed: str) -> dict[str, bytes]:
    env = dict(os.environ, PYTHONHASHSEED=hashseed)
    subprocess.run([sys.executable, "-m", "robot.cli", "trace",
                    "emu.trace.demo:app_main", "--until-ms", "60", "--out-dir",
                    str(out), "--name", "t", "--perfetto", "--json", "--vcd"],
                   cwd=ROOT, env=env, check=True, capture_output=True)
    subprocess.run([sys.executable, "-m", "robot.cli", "report", str(out / "t.bbtrace"),
                    "--format", "json", "--out", str(out / "t.report.json")],
                   cwd=ROOT, env=env, check=True, capture_output=True)
    return {p.name: p.read_bytes() for p in sorted(out.iterdir())}


def test_byte_identical_across_hash_seeds(tmp_path):
    a = _trace(tmp_path / "a", "1")
    b = _trace(tmp_path / "b", "4242")
    assert sorted(a) == ["t.bbtrace", "t.pftrace", "t.report.json", "t.trace.json", "t.vcd"]
    for name in a:
        assert a[name] == b[name], name
