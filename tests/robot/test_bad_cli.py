"""Bad command-line options: a clear error and exit 2 before anything runs (issue 20 §4)."""

from __future__ import annotations

import argparse

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot import cli_args
from robot.cli import main
from world.scenario import MAX_DURATION_MS

BAD = [
    (["run", "--duration-ms", "nan"], "--duration-ms", "finite"),
    (["run", "--duration-ms", "inf"], "--duration-ms", "finite"),
    (["run", "--demo", "--duration-ms", "nan"], "--duration-ms", "finite"),
    (["run", "--duration-ms", "1e300"], "--duration-ms", "one hour"),
    (["run", "--trace", "out.txt"], "--trace", ".pftrace"),
    (["run", "--trace", "/missing/dir/x.pftrace"], "--trace", "does not exist"),
    (["run", "--summary-json", "/missing/dir/s.json"], "--summary-json", "does not exist"),
    (["run", "--plot", "/missing/dir/p.png"], "--plot", "does not exist"),
    (["trace", "emu.trace.demo:app_main", "--until-ms", "nan"], "--until-ms", "finite"),
    (["trace", "emu.trace.demo:app_main", "--load-bin-ms=-inf"], "--load-bin-ms", "finite"),
    (["explore", "prog.py", "--until-ms", "nan"], "--until-ms", "finite"),
    (["explore", "prog.py", "--depth", "0"], "--depth", "[1, "),
    (["explore", "prog.py", "--runs", "-5"], "--runs", "[1, "),
    (["explore", "prog.py", "--jobs", "0"], "--jobs", "[1, "),
    (["explore", "robot", "--window-ms", "inf"], "--window-ms", "finite"),
    (["explore", "robot", "--timeout-s", "nan"], "--timeout-s", "finite"),
    (["replay", "r.json", "--trace", "/missing/dir/t.json"], "--trace", "does not exist"),
]


@pytest.mark.parametrize("argv, option, says", BAD, ids=[" ".join(a) for a, _, _ in BAD])
def test_bad_option_is_an_argparse_error_before_the_run(argv, option, says, capsys):
    with pytest.raises(SystemExit) as info:  # argparse's usage error, as for --format xml
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert f"argument {option}" in err and says in err and "Traceback" not in err


REPORT_BAD = [
    (["--window", "nan:inf"], "--window"), (["--window", "0:inf"], "--window"),
    (["--period", "odom=nan"], "--period odom"), (["--tolerance-ms", "nan"], "--tolerance-ms"),
    (["--load-window-ms", "nan"], "--load-window-ms"), (["--load-window-ms", "inf"],
                                                        "--load-window-ms"),
]


@pytest.mark.parametrize("extra, option", REPORT_BAD)
def test_report_rejects_non_finite_times(tmp_path, capsys, extra, option):
    assert main(["report", str(tmp_path / "none.bbtrace"), *extra]) == 2
    err = capsys.readouterr().err
    assert f"{option}: " in err and "finite" in err


def test_the_cli_time_limit_is_the_scenario_limit():
    assert cli_args.MAX_MS == MAX_DURATION_MS


@settings(max_examples=200, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                 st.text(max_size=12), st.integers(-10**30, 10**30).map(str)))
def test_time_options_accept_only_finite_bounded_numbers(text):
    for parse in (cli_args.ms, cli_args.positive_ms):
        try:
            v = parse(text)
        except argparse.ArgumentTypeError as e:
            assert str(e)
            continue
        assert 0 <= v <= cli_args.MAX_MS
