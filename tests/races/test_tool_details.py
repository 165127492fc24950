"""Small promises of the race tools: the lockset message says which access read and which
wrote; a strategy is told the run begins before it answers the first choice; program files
load as `python path/prog.py` would and modules as `python -m` would."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from emu import Kernel
from emu.detectors import default_detectors
from emu.freertos import cpu_us, vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from emu.shared import Shared
from emu.strategies import Perturb

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_lockset_message_names_the_read_as_a_read() -> None:
    def app_main() -> None:
        cell = Shared("speed", 0)

        def writer(_: object) -> None:
            cell.set(5)
            vTaskDelete(None)

        def reader(_: object) -> None:
            vTaskDelay(1)
            cpu_us(5)
            cell.get()
            vTaskDelete(None)

        def writer2(_: object) -> None:
            vTaskDelay(2)
            cell.set(6)
            vTaskDelete(None)

        xTaskCreatePinnedToCore(writer, "writer", 2048, None, 3, None, 0)
        xTaskCreatePinnedToCore(reader, "reader", 2048, None, 3, None, 1)
        xTaskCreatePinnedToCore(writer2, "writer2", 2048, None, 3, None, 0)
        vTaskDelete(None)

    k = Kernel(monitors=[default_detectors(stop="never")])
    k.run(app_main, until_ms=10)
    msgs = [f.message for f in k.findings if f.kind == "lockset"]
    assert len(msgs) == 1, k.findings
    assert "'reader' read it at" in msgs[0] and "'writer2' wrote it at" in msgs[0], msgs[0]


def test_strategy_begin_comes_before_the_first_choice() -> None:
    seen: list[str] = []

    class Spy(Perturb):
        def begin(self, kernel: object) -> None:
            seen.append("begin")
            super().begin(kernel)

        def choose(self, kind: str, n: int, task: object, index: int) -> int:
            seen.append(kind)
            return super().choose(kind, n, task, index)

    def app_main() -> None:
        vTaskDelete(None)

    Kernel(strategy=Spy(())).run(app_main, until_ms=1)
    assert seen[:2] == ["begin", "tick_phase"]


_PROG = """
from helper import work
from emu.freertos import vTaskDelete

def app_main():
    work()
    vTaskDelete(None)
"""
_HELPER = """
from emu.freertos import cpu_us

def work():
    cpu_us(10)
"""


def _cli(args: list[str], cwd: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "robot.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": ROOT})


def test_program_files_and_modules_import_their_siblings(tmp_path: object) -> None:
    d = os.path.join(str(tmp_path), "proj")
    os.makedirs(d)
    with open(os.path.join(d, "prog.py"), "w") as f:
        f.write(textwrap.dedent(_PROG))
    with open(os.path.join(d, "helper.py"), "w") as f:
        f.write(textwrap.dedent(_HELPER))
    by_path = _cli(["explore", os.path.join("proj", "prog.py"), "--runs", "3",
                    "--until-ms", "2"], cwd=str(tmp_path))
    assert by_path.returncode == 0, by_path.stdout + by_path.stderr
    by_module = _cli(["explore", "prog:app_main", "--runs", "3", "--until-ms", "2"], cwd=d)
    assert by_module.returncode == 0, by_module.stdout + by_module.stderr
