"""The robot run's measured figures: pose error over time, tags, packets by kind, map agreement.

Emulator output only (never the Serial log). `PoseTrack` samples the true pose (the world) and
the published pose (PoseBus, as the net_tx task reads it) at a fixed virtual-time step; the
other figures are read after the run from the host's received frames and the firmware objects'
test-side counters. `summary_dict` gathers the whole run summary for ``--summary-json``;
`plot_run` draws the trajectories, the tag sightings and the final occupancy map.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

SAMPLE_MS = 100
MAP_OCCUPIED_MIN = 10  # a cell with at least two hits more than frees (+5 per hit, -2 per miss)
WALL_SAMPLE_MM = 5.0
PACKET_KINDS = {"PosePacket": "pose", "AprilTagsPacket": "apriltags", "Scan3DPacket": "scan3d",
                "MapFullPacket": "map", "MapDeltaPacket": "map_delta",
                "SnapshotPacket": "snapshot", "LidarPacket": "lidar_legacy"}


def wrap_deg(a: float) -> float:
    """An angle in degrees wrapped to [-180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


@dataclass
class PoseTrack:
    """(t_ms, true x, y, yaw deg, estimated x, y, yaw deg) samples."""

    samples: list[tuple[float, float, float, float, float, float, float]] = field(
        default_factory=list)

    def sample(self, robot: Any) -> None:
        """Append the true and the published pose now."""
        fw = robot.app.firmware
        if fw is None:
            return
        tr = robot.world.pose()
        est = fw.pose.peek()
        self.samples.append((robot.kernel.now_ns / 1e6, tr.x_mm, tr.y_mm,
                             math.degrees(tr.yaw_rad), est.x_mm, est.y_mm,
                             math.degrees(est.yaw_rad)))

    def errors(self, from_ms: float = 0.0) -> dict[str, float]:
        """RMS position and yaw error over the samples from ``from_ms`` on."""
        s = [x for x in self.samples if x[0] >= from_ms]
        if not s:
            return {"rms_error_mm": math.nan, "rms_yaw_error_deg": math.nan, "samples": 0}
        pos = [math.hypot(e[4] - e[1], e[5] - e[2]) for e in s]
        yaw = [wrap_deg(e[6] - e[3]) for e in s]
        return {"rms_error_mm": math.sqrt(sum(p * p for p in pos) / len(pos)),
                "rms_yaw_error_deg": math.sqrt(sum(y * y for y in yaw) / len(yaw)),
                "samples": len(s)}


def packets_by_kind(robot: Any) -> dict[str, int]:
    """Robot->host messages the host received, by kind (text frames as 'text')."""
    from services.net.ws_codec import decode_outgoing
    c: Counter[str] = Counter({k: 0 for k in ("pose", "apriltags", "scan3d", "map",
                                              "map_delta", "snapshot", "text")})
    for sent in robot.net.outbox:
        if isinstance(sent.frame, str):
            c["text"] += 1
            continue
        name = type(decode_outgoing(sent.frame)).__name__
        c[PACKET_KINDS.get(name, "other")] += 1
    return dict(sorted(c.items()))


def tag_figures(robot: Any, duration_ms: float) -> dict[str, Any]:
    """Frames processed, frames with tags and detections per id, with rates per second."""
    fw = robot.app.firmware
    at = getattr(fw, "apriltag", None)
    if at is None:
        return {"frames": 0, "frames_with_tags": 0, "per_id": {}, "per_second": 0.0}
    st = at.stats
    secs = duration_ms / 1000.0 if duration_ms else 1.0
    return {"frames": st.frames, "frames_with_tags": st.frames_with_hits,
            "per_id": {str(k): v for k, v in sorted(st.hits_by_id.items())},
            "per_second": st.frames_with_hits / secs,
            "packets": st.packets}


def wall_cells(robot: Any, om: Any) -> set[tuple[int, int]]:
    """Map cells crossed by the arena's walls and the obstacles' outlines."""
    from services.occupancy_map import CELL_MM, NX, NY
    arena = robot.world.arena
    segs = [((w.x0, w.y0), (w.x1, w.y1)) for w in arena.walls]
    for b in arena.boxes:
        pts = [tuple(p) for p in b.corners()]
        segs += list(zip(pts, pts[1:] + pts[:1], strict=True))
    out: set[tuple[int, int]] = set()
    for (x0, y0), (x1, y1) in segs:
        n = max(1, int(math.hypot(x1 - x0, y1 - y0) / WALL_SAMPLE_MM))
        for i in range(n + 1):
            x, y = x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n
            r, c = math.floor((x - om.ox) / CELL_MM), math.floor((y - om.oy) / CELL_MM)
            if 0 <= r < NX and 0 <= c < NY:
                out.add((r, c))
    return out


def map_figures(robot: Any) -> dict[str, Any]:
    """IoU of the map's occupied cells (value >= 10) with the cells the true walls cross."""
    fw = robot.app.firmware
    om = getattr(fw, "occ_map", None)
    if om is None:
        return {"map_iou": None}
    from services.occupancy_map import NY
    occ = {(i // NY, i % NY) for i, v in enumerate(om.cells) if v >= MAP_OCCUPIED_MIN}
    walls = wall_cells(robot, om)
    union = occ | walls
    iou = len(occ & walls) / len(union) if union else 0.0
    return {"map_iou": iou, "occupied_cells": len(occ), "wall_cells": len(walls),
            "origin_mm": [om.ox, om.oy]}


def summary_dict(robot: Any, summary: Any, track: PoseTrack, duration_ms: float,
                 wall_s: float) -> dict[str, Any]:
    """The whole run summary as plain data (the --summary-json document)."""
    k = robot.kernel
    fixes = [n for n in robot.fixes.names() if getattr(robot.fixes, n)]
    rows = summary.task_rows(k.now_ns)
    tags = tag_figures(robot, duration_ms)
    first_tag = next((t for t, line in zip(k.log_times, k.log, strict=True)
                      if line.startswith("[ArUco]") and " fps " in line), None)
    tr = robot.world.pose()
    est = robot.app.firmware.pose.peek() if robot.app.firmware else None
    errs = track.errors()
    from_ms = first_tag / 1e6 if first_tag is not None else 0.0
    errs_loc = track.errors(from_ms)
    pose: dict[str, Any] = {
        "true": [tr.x_mm, tr.y_mm, math.degrees(tr.yaw_rad)],
        "estimated": None if est is None else [est.x_mm, est.y_mm,
                                               wrap_deg(math.degrees(est.yaw_rad))],
        "rms_error_mm": errs["rms_error_mm"], "rms_yaw_error_deg": errs["rms_yaw_error_deg"],
        "rms_error_mm_since_camera": errs_loc["rms_error_mm"],
        "camera_from_ms": from_ms, "sample_ms": SAMPLE_MS,
    }
    if est is not None:
        pose["final_error"] = [est.x_mm - tr.x_mm, est.y_mm - tr.y_mm,
                               wrap_deg(math.degrees(est.yaw_rad - tr.yaw_rad))]
    return {
        "scenario": robot.scenario.name, "seed": robot.scenario.seed, "profile": robot.profile,
        "fixes": fixes, "virtual_ms": k.now_ns / 1e6, "wall_s": wall_s,
        "real_time_factor": (k.now_ns / 1e9) / wall_s if wall_s > 0 else None,
        "tasks": {r["task"]: {kk: v for kk, v in r.items() if kk != "task"} for r in rows},
        "packets_sent": packets_by_kind(robot),
        "pose": pose,
        "tags_detected": tags,
        **map_figures(robot),
        "findings": [str(f).splitlines()[0] for f in k.findings],
        "serial_lines": len(k.log),
    }


def plot_run(robot: Any, track: PoseTrack, path: str) -> None:
    """True and estimated trajectories, tag sightings and the final occupancy map, one PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    fig, ax = plt.subplots(figsize=(8, 6), dpi=110)
    fw = robot.app.firmware
    om = getattr(fw, "occ_map", None)
    if om is not None:
        from services.occupancy_map import CELL_MM, NX, NY
        img = np.frombuffer(bytes(om.cells), np.uint8).reshape(NX, NY).astype(float)
        ax.imshow(img.T, origin="lower", cmap="Greys", vmin=0, vmax=100, alpha=0.7,
                  extent=(om.ox, om.ox + NX * CELL_MM, om.oy, om.oy + NY * CELL_MM))
    arena = robot.world.arena
    for w in arena.walls:
        ax.plot([w.x0, w.x1], [w.y0, w.y1], color="tab:brown", lw=2)
    s = track.samples
    if s:
        ax.plot([e[1] for e in s], [e[2] for e in s], color="tab:green", label="true")
        ax.plot([e[4] for e in s], [e[5] for e in s], color="tab:blue", label="estimated")
    at = getattr(fw, "apriltag", None)
    seen = at.stats.hits_by_id if at is not None else {}
    for tag in arena.tags:
        n = seen.get(tag.id, 0)
        ax.scatter([tag.x], [tag.y], s=20 + min(200, n), color="tab:red" if n else "grey",
                   zorder=3)
        ax.annotate(f"{tag.id}: {n}", (tag.x, tag.y), fontsize=7)
    ax.set_xlim(-100, arena.width + 100)
    ax.set_ylim(-100, arena.height + 100)
    ax.set_aspect("equal")
    ax.set_xlabel("x mm")
    ax.set_ylabel("y mm")
    ax.set_title(f"{robot.scenario.name}, profile {robot.profile}: trajectories, tag "
                 "sightings (id: frames), occupancy map")
    ax.legend(loc="upper right", fontsize=8)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
