"""``bugbot-emu serve`` and ``bugbot-emu replay-session``: the live robot and its exact replay."""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from pathlib import Path
from typing import Any

from robot.cli import CliError
from robot.cli_args import natural, output_path, port, positive_ms, speed, trace_path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="the robot live behind real HTTP/WebSocket/MJPEG servers")
    p.add_argument("--scenario", metavar="FILE", help="a scenario TOML file (default: built-in); "
                   "its world and faults are used, its host-command timeline is not")
    p.add_argument("--seed", type=natural, default=None, help="seed (default: the scenario's)")
    p.add_argument("--fix", action="append", default=[], metavar="NAME",
                   help="enable a firmware fix option (repeatable; 'list' lists them)")
    p.add_argument("--profile", default=None, metavar="NAME",
                   help="firmware build profile (seed or shipped; default: the scenario's)")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--http-port", type=port, default=8080,
                   help="the robot's port 80 (WebSocket /ws, /config, /api/config, static "
                   "files); default 8080, 0: any free port")
    p.add_argument("--camera-port", type=port, default=8081,
                   help="the robot's port 81 (/camera.jpg, /mjpeg); default 8081")
    p.add_argument("--debug-port", type=port, default=None,
                   help="also serve GET /truth and GET /status on this port (off by default)")
    p.add_argument("--ui", metavar="DIR", help="a LittleFS data directory (a copy of the BugBot "
                   "firmware/data): flashed into the robot's LittleFS and served on port 80")
    p.add_argument("--speed", type=speed, default=1.0,
                   help="virtual seconds per wall second (default 1.0)")
    p.add_argument("--record", metavar="SESSION", type=output_path,
                   help="write every host input with its virtual arrival time to SESSION")
    p.add_argument("--trace", metavar="PATH", type=trace_path,
                   help="write a trace of the live run (format by extension, as run --trace)")
    p.add_argument("--duration-ms", type=positive_ms, default=None,
                   help="stop after this much virtual time (default: run until Ctrl-C)")
    p.add_argument("--fast-boot-ms", type=positive_ms, default=None,
                   help="run the first N ms of virtual time as fast as possible before "
                   "opening the sockets (the robot boots in about 4 s)")
    p.set_defaults(func=serve_command)

    r = sub.add_parser("replay-session", help="rerun a recorded serve session offline, exactly")
    r.add_argument("session", metavar="SESSION", help="a file written by serve --record")
    r.add_argument("--ui", metavar="DIR", help="the UI directory the session served, if it "
                   "moved (its content must be the same)")
    r.add_argument("--trace", metavar="PATH", type=trace_path, help="write a trace of the replay")
    r.add_argument("--summary-json", metavar="PATH", type=output_path,
                   help="write the replay's results and the comparison as JSON")
    r.set_defaults(func=replay_command)


def run_config(args: argparse.Namespace) -> Any:
    """The RunConfig the serve options describe (checked: a bad one is a CliError)."""
    from robot.live_robot import RunConfig, default_scenario_text, ui_digest
    from robot.robot_run import load_scenario_arg, parse_fixes
    from services.profiles import PROFILES

    sc = load_scenario_arg(args.scenario)  # validates the file
    text = default_scenario_text() if args.scenario is None else \
        Path(args.scenario).read_text(encoding="utf-8")
    parse_fixes(args.fix)
    fixes = tuple(part.strip() for n in args.fix for part in n.split(",") if part.strip())
    if args.profile is not None and args.profile not in PROFILES:
        raise CliError(f"unknown --profile {args.profile!r}; known: {', '.join(PROFILES)}")
    ui = None
    digest = None
    if args.ui is not None:
        if not Path(args.ui).is_dir():
            raise CliError(f"--ui {args.ui}: not a directory")
        ui = str(Path(args.ui).resolve())
        digest = ui_digest(ui)
        if not (Path(ui) / "index.html").is_file():
            print(f"bugbot-emu serve: note: {args.ui} has no index.html; GET / redirects to "
                  f"/config, as the firmware does", file=sys.stderr)
    return RunConfig(text, sc.name, str(args.scenario or "default_scenario.toml"), args.seed,
                     args.profile, fixes, ui, digest)


def serve_command(args: argparse.Namespace) -> int:
    from robot.robot_run import finish_recorder, make_recorder
    from robot.serve import LiveServer, ServeOptions

    config = run_config(args)
    recorder = make_recorder(args.trace) if args.trace else None
    opts = ServeOptions(args.host, args.http_port, args.camera_port, args.debug_port,
                        args.speed, args.record,
                        None if args.duration_ms is None else round(args.duration_ms * 1e6),
                        0 if args.fast_boot_ms is None else round(args.fast_boot_ms * 1e3) * 1000)
    try:
        server = LiveServer(config, opts, [recorder] if recorder else [])
    except ValueError as e:
        raise CliError(str(e)) from e

    async def main() -> dict[str, Any]:
        try:
            await server.start()
        except OSError as e:
            raise CliError(f"cannot open the robot's ports on {args.host}: {e.strerror or e}") \
                from e
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, server.stop)
        print("BugBot emulator serving (Ctrl-C stops):", flush=True)
        for line in server.urls():
            print("  " + line, flush=True)
        return await server.run_forever()

    try:
        results = asyncio.run(main())
    finally:
        server.close()
    st = server.status()
    print(f"\nstopped at {results['end_ns'] / 1e6:.1f} ms virtual; {results['inputs']} host "
          f"inputs, {results['packets']} packets sent; max lag {st['max_lag_ms']:.0f} ms; "
          f"event hash {results['event_hash']}", flush=True)
    if args.record:
        print(f"session written to {args.record} (bugbot-emu replay-session {args.record})",
              flush=True)
    if recorder is not None:
        finish_recorder(recorder, args.trace, sys.stdout)
    return 0


def replay_command(args: argparse.Namespace) -> int:
    from robot.robot_run import finish_recorder, make_recorder
    from robot.session import COMPARED, code_digest, load_session, replay_session

    try:
        session = load_session(args.session)
    except ValueError as e:
        raise CliError(str(e)) from e
    recorder = make_recorder(args.trace) if args.trace else None
    try:
        res = replay_session(session, ui_dir=args.ui, monitors=[recorder] if recorder else [])
    except ValueError as e:
        raise CliError(str(e)) from e
    r = res.results
    print(f"replayed {len(session.inputs)} host inputs to {r['end_ns'] / 1e6:.1f} ms virtual: "
          f"event hash {r['event_hash']}, {r['serial_lines']} Serial lines, {r['packets']} "
          f"packets")
    if session.end is None:
        print("the session has no end line (the server was killed): replayed to its last input, "
              "nothing to compare")
    elif res.matches:
        print("reproduces the live run exactly: " + ", ".join(COMPARED) + " all equal")
    else:
        for k in res.mismatches:
            print(f"MISMATCH {k}: live {session.end.get(k)!r}, replay {r.get(k)!r}")
        if session.code is not None and session.code != code_digest():
            print("note: this emulator's code differs from the one that recorded the session "
                  "(robot.session.code_digest); the mismatch may come from that")
    if args.summary_json:
        with open(args.summary_json, "w") as f:
            json.dump({"results": r, "recorded": session.end, "matches": res.matches,
                       "mismatches": res.mismatches}, f, indent=1, sort_keys=True)
        print(f"summary written to {args.summary_json}")
    if recorder is not None:
        finish_recorder(recorder, args.trace, sys.stdout)
    return 0 if (session.end is None or res.matches) else 1
