"""`bugbot-emu trace` and `bugbot-emu report`, and their errors (exit 2, clear message)."""

from __future__ import annotations

import json

import pytest

from robot.cli import main

PROG = '''
from emu.freertos import *
def app_main():
    def per(_):
        last = [xTaskGetTickCount()]
        while True:
            cpu_us(1000); xTaskDelayUntil(last, pdMS_TO_TICKS(5))
    xTaskCreatePinnedToCore(per, "per", 4096, None, 3, None, 1)
'''


@pytest.fixture(scope="module")
def traced(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    prog = d / "prog.py"
    prog.write_text(PROG)
    out = d / "out"
    rc = main(["trace", str(prog), "--until-ms", "50", "--out-dir", str(out), "--perfetto",
               "--json", "--vcd"])
    assert rc == 0
    return d, out


def test_trace_writes_every_format(traced, capsys):
    _, out = traced
    for suffix in (".bbtrace", ".pftrace", ".trace.json", ".vcd"):
        assert (out / f"prog{suffix}").stat().st_size > 0
    json.loads((out / "prog.trace.json").read_text())


def test_trace_defaults_to_perfetto_and_prints_the_report(tmp_path, traced, capsys):
    d, _ = traced
    rc = main(["trace", str(d / "prog.py") + ":app_main", "--until-ms", "20", "--out-dir",
               str(tmp_path), "--name", "x", "--report"])
    assert rc == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.bbtrace", "x.pftrace"]
    out = capsys.readouterr().out
    assert "ui.perfetto.dev" in out and "Tasks" in out and "per" in out


def test_report_text_json_png(traced, tmp_path, capsys):
    _, out = traced
    trace = str(out / "prog.bbtrace")
    assert main(["report", trace]) == 0
    assert "Timing report" in capsys.readouterr().out
    assert main(["report", trace, "--format", "json", "--period", "per=5",
                 "--window", "0:20", "--png", str(tmp_path / "png")]) == 0
    data = json.loads(capsys.readouterr().out)
    per = [t for t in data["tasks"] if t["name"] == "per"][0]
    assert per["expected_period_ns"] == 5_000_000 and per["deadline_misses"] == 0
    assert data["window"]["cores"][1]["load_pct"] == 20.0
    assert (tmp_path / "png" / "timeline.png").exists()
    assert main(["report", trace, "--out", str(tmp_path / "r.txt")]) == 0
    assert "Timing report" in (tmp_path / "r.txt").read_text()


@pytest.mark.parametrize("args, message", [
    (["report", "{dir}/missing.bbtrace"], "cannot read"),
    (["report", "{dir}/garbage.bbtrace"], "not a bugbot-emu trace"),
    (["report", "{dir}/cut.bbtrace"], "truncated"),
    (["report", "{trace}", "--window", "5"], "START:END"),
    (["report", "{trace}", "--window", "9:3"], "END must be after START"),
    (["report", "{trace}", "--window", "a:b"], "not a number"),
    (["report", "{trace}", "--period", "per"], "TASK=MS"),
    (["report", "{trace}", "--period", "nobody=5"], "names no task"),
    (["report", "{trace}", "--load-window-ms", "0"], "must be positive"),
    (["trace", "{dir}/nothere.py"], "not found"),
    (["trace", "no_such_module_xyz:main"], "cannot import"),
    (["trace", "{dir}/prog.py", "--until-ms", "0"], "--until-ms"),
])
def test_errors_exit_2_with_a_message(traced, tmp_path, capsys, args, message):
    d, out = traced
    (d / "garbage.bbtrace").write_bytes(b"hello, world")
    data = (out / "prog.bbtrace").read_bytes()
    (d / "cut.bbtrace").write_bytes(data[:len(data) - 20])
    argv = [a.format(dir=d, trace=out / "prog.bbtrace") for a in args]
    if argv[0] == "trace":
        argv += ["--out-dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("bugbot-emu: error:") and message in err


def test_bad_option_values_are_argparse_errors(traced):
    _, out = traced
    with pytest.raises(SystemExit) as e:
        main(["report", str(out / "prog.bbtrace"), "--format", "xml"])
    assert e.value.code == 2


def test_a_failing_program_still_writes_its_trace(tmp_path, capsys):
    prog = tmp_path / "bad.py"
    prog.write_text("def app_main():\n    raise RuntimeError('boom')\n")
    assert main(["trace", str(prog), "--until-ms", "5", "--out-dir", str(tmp_path)]) == 1
    assert (tmp_path / "bad.bbtrace").exists()
    assert "boom" in capsys.readouterr().err
