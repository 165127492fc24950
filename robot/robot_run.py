"""``bugbot-emu run`` on the robot: build it from a scenario, run with progress, print a summary."""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from robot.cli import CliError
from robot.run_summary import RunSummary

#: Serial lines worth showing in the boot highlights (substrings)
BOOT_HIGHLIGHTS = ("[BugBot]", "[I2C scan]", "[CONFIG] wifi=", "[CONFIG] ERROR", "[WiFi]",
                   "[LidarLib]", "[BMI270]", "[Odom]", "FAIL", "fail", "rst:", "Guru")
SLICES = 40


def parse_fixes(names: list[str]) -> Any:
    """FirmwareFixes with the named options on; 'list' prints them and exits."""
    from services.fixes import FirmwareFixes
    fields = {f.name: f for f in dataclasses.fields(FirmwareFixes)}
    if "list" in names:
        for name, f in fields.items():
            doc = f.metadata.get("doc", "") if f.metadata else ""
            print(f"{name:24s} {doc}")
        raise SystemExit(0)
    on = {}
    for n in names:
        for part in n.split(","):
            part = part.strip()
            if part == "all":
                on.update({k: True for k in fields})
            elif part not in fields:
                raise CliError(f"unknown fix option {part!r}; known: {', '.join(fields)}, all")
            else:
                on[part] = True
    return FirmwareFixes(**on)


def load_scenario_arg(path: str | None) -> Any:
    from world.scenario import ScenarioError, default_scenario, load_scenario
    if path is None:
        return default_scenario()
    if not Path(path).is_file():
        raise CliError(f"scenario file not found: {path}")
    try:
        return load_scenario(path)
    except ScenarioError as e:
        raise CliError(f"bad scenario {path}: {e}") from e


def run_robot(args: argparse.Namespace, out: TextIO | None = None) -> int:
    from robot.assembly import build_robot

    out = sys.stdout if out is None else out
    scenario = load_scenario_arg(args.scenario)
    fixes = parse_fixes(args.fix)
    if args.seed is not None and args.seed < 0:
        raise CliError(f"--seed must be >= 0, not {args.seed}")
    profile = getattr(args, "profile", None)
    if profile is not None:
        from services.profiles import PROFILES
        if profile not in PROFILES:
            raise CliError(f"unknown --profile {profile!r}; known: {', '.join(PROFILES)}")
    summary = RunSummary()
    monitors: list[Any] = [summary]
    recorder = None
    if args.trace:
        recorder = make_recorder(args.trace)
        monitors.append(recorder)
    try:
        robot = build_robot(scenario, seed=args.seed, fixes=fixes, monitors=monitors,
                            profile=profile)
    except ValueError as e:  # a scenario fault the bus cannot arm
        raise CliError(f"bad scenario {args.scenario or 'default'}: {e}") from e
    duration = args.duration_ms if args.duration_ms is not None else scenario.duration_ms
    from robot.run_figures import SAMPLE_MS, PoseTrack
    track = PoseTrack()
    steps = max(1, math.ceil(duration / SAMPLE_MS))
    t0 = time.perf_counter()
    try:
        shown = 0
        for i in range(1, steps + 1):
            robot.run(until_ms=min(duration, i * SAMPLE_MS))
            track.sample(robot)
            if not args.quiet and i * SLICES // steps > shown:
                shown = i * SLICES // steps
                progress(i / steps, robot.kernel.now_ns / 1e6, time.perf_counter() - t0)
            if robot.kernel.ended:
                break
        wall = time.perf_counter() - t0
        if not args.quiet:
            sys.stderr.write("\n")
        print_summary(robot, summary, duration, wall, out)
        from robot.fault_report import fault_lines
        for line in fault_lines(robot, track.samples):
            print(("\n" if line.startswith("Faults") else "") + line, file=out)
        print_figures(robot, summary, track, duration, wall, out,
                      getattr(args, "summary_json", None), getattr(args, "plot", None))
        if recorder is not None:
            finish_recorder(recorder, args.trace, out)
    finally:
        robot.close()
    return 1 if robot.kernel.failed else 0


def progress(frac: float, t_ms: float, wall: float) -> None:
    width = 30
    bar = "#" * round(frac * width)
    sys.stderr.write(f"\r[{bar:<{width}}] {t_ms / 1000:7.2f} s virtual  {wall:6.2f} s wall")
    sys.stderr.flush()


def make_recorder(path: str) -> Any:
    try:
        from emu.trace import Recorder  # type: ignore[attr-defined]
    except ImportError as e:
        raise CliError(f"tracing is not available in this tree: {e}") from e
    return Recorder()


def finish_recorder(recorder: Any, path: str, out: TextIO) -> None:
    from emu.trace import export_by_extension  # type: ignore[attr-defined]
    export_by_extension(recorder, path)
    print(f"\ntrace written to {path}", file=out)


def last_pose(robot: Any) -> tuple[float, float, float] | None:
    """The last pose telemetry packet the host received: (x mm, y mm, yaw deg)."""
    from services.net.ws_codec import decode_outgoing
    from services.net.ws_packets import PosePacket
    for sent in reversed(robot.net.outbox):
        if isinstance(sent.frame, bytes):
            pkt = decode_outgoing(sent.frame)
            if isinstance(pkt, PosePacket):
                return pkt.x_mm, pkt.y_mm, pkt.yaw_deg
    return None


def print_summary(robot: Any, summary: RunSummary, duration_ms: float, wall: float,
                  out: TextIO) -> None:
    k = robot.kernel
    sc = robot.scenario
    p = lambda *a: print(*a, file=out)  # noqa: E731
    rtf = (k.now_ns / 1e9) / wall if wall > 0 else float("inf")
    p(f"BugBot emulator: scenario '{sc.name}', seed {sc.seed}, "
      f"{k.now_ns / 1e6:.0f} ms virtual in {wall:.2f} s wall ({rtf:.1f}x real time)")
    fixes = [f.name for f in dataclasses.fields(robot.fixes) if getattr(robot.fixes, f.name)]
    p(f"firmware: {'faithful (no fix options)' if not fixes else 'fixes ' + ', '.join(fixes)}")
    p(f"event hash: {robot.event_hash()} (events, their times and the final world state)")
    from services.profiles import PROFILES
    p(f"profile: {robot.profile} ({PROFILES[robot.profile].doc})")
    p("\nBoot log (highlights):")
    shown = 0
    for t, line in zip(k.log_times, k.log, strict=True):
        if any(h in line for h in BOOT_HIGHLIGHTS):
            p(f"  {t / 1e6:9.1f} ms  {line[:100]}")
            shown += 1
            if shown >= 30:
                break
    p(f"  ({len(k.log)} Serial lines in all)")
    p("\nTasks (a task with phases has a row per phase; rates over the phase's own time):")
    p(f"  {'task':12s} {'phase':18s} {'core':>4s} {'prio':>4s} {'acts':>6s} {'rate Hz':>8s} "
      f"{'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'misses':>6s} {'cpu %':>6s}")
    rows = summary.task_rows(k.now_ns)
    for r in sorted(rows, key=lambda r: (str(r["core"]), -r["prio"], r["task"], r["from_ms"])):
        phase = r["phase"] if r["phase"] == "-" else \
            f"{r['phase']}@{r['from_ms'] / 1000:.1f}s"
        p(f"  {r['task']:12s} {phase:18s} {r['core']!s:>4s} {r['prio']:4d} "
          f"{r['activations']:6d} {r['rate_hz']:8.1f} {r['period_p50_ms']:7.2f} "
          f"{r['period_p99_ms']:7.2f} {r['period_max_ms']:7.2f} {r['overruns']:6d} "
          f"{r['cpu_pct']:6.1f}")
    p(imu_ready_line(robot, k.now_ns))
    for line in cost_lines(robot):
        p(line)
    for h in summary.holds.values():
        p(f"\n{h.name}: {h.takes} takes, {h.timeouts} failed or timed-out takes; longest hold:")
        for name, ns in sorted(h.longest.items(), key=lambda kv: -kv[1]):
            p(f"  {name:12s} {ns / 1e6:9.2f} ms  (total {h.total[name] / 1e6:9.1f} ms)")
    p(f"\nFindings: {len(k.findings)}")
    for f in k.findings[:20]:
        p(f"  {str(f).splitlines()[0][:160]}")
    truth = robot.world.pose()
    p("\nPose at end:")
    p(f"  true       x {truth.x_mm:8.1f} mm  y {truth.y_mm:8.1f} mm  yaw "
      f"{math.degrees(truth.yaw_rad):8.2f} deg")
    est = last_pose(robot)
    if est is None:
        p("  estimated  (no pose telemetry received)")
    else:
        turned = math.degrees(truth.yaw_rad) - sc.robot.yaw_deg  # the IMU yaw starts at 0
        err = wrap_deg(est[2] - turned)
        what = ("the shipped firmware publishes IMU yaw only, x/y stay 0"
                if robot.profile == "shipped" else "PoseBus: the EKF's x/y/yaw and odom's yaw")
        p(f"  estimated  x {est[0]:8.1f} mm  y {est[1]:8.1f} mm  yaw {est[2]:8.2f} deg "
          f"(true turn since boot {wrap_deg(turned):+.2f} deg, yaw error {err:+.2f} deg; "
          f"{what})")
    from robot.actuator_board import actuator_lines
    for line in actuator_lines(robot):
        p(line)


def cost_lines(robot: Any) -> list[str]:
    """Serial's waits on the USB-CDC buffer (with a host attached) and this boot's flash stalls."""
    k = robot.kernel
    out = []
    cdc = k.hw.get("hwcdc")
    if cdc is not None and cdc.host_attached:
        st = cdc.stats
        longest = max(st.wait_spans, key=lambda s: s[1] - s[0], default=None)
        who = f", longest {st.longest_wait_ns / 1e6:.1f} ms ({longest[2]})" if longest else ""
        out.append(f"Serial (USB-CDC, host at {cdc.rate} B/s): {st.bytes_written} bytes, "
                   f"{st.waits} waits on a full TX buffer, {st.wait_ns / 1e6:.1f} ms in all{who}; "
                   f"{st.bytes_dropped} bytes lost")
    op = k.locals.get("flash_op")
    if op is not None:
        st = op.stats
        total = sum(b - a for a, b, _ in st.stalls) / 1e6
        out.append(f"Flash: {st.erases} sector erases, {st.programs} page programs; both cores "
                   f"stalled {total:.1f} ms in all (this boot)")
    return out


def imu_ready_line(robot: Any, now_ns: int) -> str:
    """When odom's IMU became ready in this boot, or that it did not within the run."""
    fw = getattr(robot.app, "firmware", None)
    odom = getattr(fw, "odom", None)
    ready = getattr(odom, "ready_ns", None)
    boot = robot.kernel.boot_ns
    if ready is None:
        return (f"IMU: not ready within the run ({(now_ns - boot) / 1e6:.0f} ms of this boot): "
                f"odom is still in its IMU init and bias calibration, the published yaw stays 0")
    return (f"IMU: ready at {(ready - boot) / 1e6:.1f} ms of this boot (odom's BMI270 init and "
            f"300-sample bias calibration done; its periodic loop from then on)")


def wrap_deg(a: float) -> float:
    """An angle in degrees wrapped to [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


def print_figures(robot: Any, summary: RunSummary, track: Any, duration_ms: float, wall: float,
                  out: TextIO, json_path: str | None, plot_path: str | None) -> None:
    """Pose error over time, tags, packets by kind, map agreement; the JSON and the plot."""
    import json

    from robot.run_figures import plot_run, summary_dict
    d = summary_dict(robot, summary, track, duration_ms, wall)
    p = lambda *a: print(*a, file=out)  # noqa: E731
    ps = d["pose"]
    p(f"\nPose error over time (published vs true, every {ps['sample_ms']} ms):")
    p(f"  RMS position error {ps['rms_error_mm']:.1f} mm over the run, "
      f"{ps['rms_error_mm_since_camera']:.1f} mm from the first camera frame "
      f"({ps['camera_from_ms']:.0f} ms); RMS yaw error {ps['rms_yaw_error_deg']:.2f} deg")
    if "final_error" in ps:
        ex, ey, eyaw = ps["final_error"]
        p(f"  final error x {ex:+.1f} mm  y {ey:+.1f} mm  yaw {eyaw:+.2f} deg")
    t = d["tags_detected"]
    per_id = ", ".join(f"{k}: {v}" for k, v in t["per_id"].items()) or "none"
    p(f"\nTags: {t['frames']} frames processed, {t['frames_with_tags']} with tags "
      f"({t['per_second']:.1f}/s over the run); detections per id: {per_id}")
    p("\nPackets sent: " + ", ".join(f"{k} {v}" for k, v in d["packets_sent"].items()))
    if d.get("map_iou") is not None:
        p(f"\nOccupancy map: IoU {d['map_iou']:.3f} of the cells with value >= 10 "
          f"({d['occupied_cells']}) with the cells the true walls cross ({d['wall_cells']})")
    if json_path:
        with open(json_path, "w") as f:
            json.dump(d, f, indent=1, sort_keys=True, default=str)
        p(f"\nsummary written to {json_path}")
    if plot_path:
        plot_run(robot, track, plot_path)
        p(f"plot written to {plot_path}")
