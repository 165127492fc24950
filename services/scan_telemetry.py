"""The seed's LiDAR -> world -> host flow, run by WiFiService's `net_tx` task (seed profile).

The seed architecture (flow 3): LidarProjector::computeWorldPoints32 with the PoseBus pose,
WebWS::sendScan3D (0x5343) to the host, OccupancyMap::markRay updated in the TX task, then
sendMap (0x4D41) when the origin changed or sendMapDelta (0x4D44) when cells changed
(OccupancyMap.h:50-65). The firmware has no caller of any of this; the rate is the one it
computes and never uses: `startWithTelemetry`'s lidar_hz (main.cpp passes telemetry_rate_hz,
5 Hz by default), one pass per period with deadlines advancing by whole periods like the pose.
"""

from __future__ import annotations

from typing import Any

from services.costs import cost
from services.lidar_projector import POINTS, LidarProjector
from services.net.ws_packets import MapDeltaPacket, MapFullPacket, MapHeader, Scan3DPacket
from services.occupancy_map import CELL_MM, NX, NY, OccupancyMap

WALK_IN_RAY_COST = 2 * (NX + NY)  # loop iterations occmap.mark_ray's figure stands for


class ScanTelemetry:
    """One scan/map pass: project, send the scan, mark the rays, send the map or its delta."""

    def __init__(self, projector: LidarProjector, occ_map: OccupancyMap | None, bus: Any) -> None:
        self.projector = projector
        self.map = occ_map
        self.bus = bus
        self.xw = [0.0] * POINTS
        self.yw = [0.0] * POINTS
        self.zw = [0.0] * POINTS
        self.scan_seq = 0
        self.map_seq = 0

    def run_pass(self, ws: Any, now_ms: int) -> None:
        """One pass at ``now_ms`` (millis): scan3D, map marking, map or delta."""
        mask = [0]
        if not self.projector.compute_world_points32(self.xw, self.yw, self.zw, mask):
            return
        m = mask[0]
        pts = tuple((self.xw[k], self.yw[k], self.zw[k]) for k in range(POINTS) if m >> k & 1)
        cost("net_tx.scan3d")
        ws.send_binary(Scan3DPacket(self.scan_seq, now_ms, pts).pack())
        self.scan_seq = (self.scan_seq + 1) & 0xFFFFFFFF
        om = self.map
        if om is None:
            return
        p = self.bus.get()
        om.recenter(p.x_mm, p.y_mm)
        for x, y, _ in pts:
            cost("occmap.mark_ray")
            steps = om.mark_ray(p.x_mm, p.y_mm, x, y)
            if steps > WALK_IN_RAY_COST:  # a NaN or far point: the chip walks on for billions
                cost("occmap.ray_step", steps - WALK_IN_RAY_COST)
        head = MapHeader(self.map_seq, now_ms, p.x_mm, p.y_mm, p.yaw_rad, om.ox, om.oy, CELL_MM,
                         NX, NY)
        if om.origin_changed:
            cost("net_tx.map_full")
            ws.send_binary(MapFullPacket(head, bytes(om.cells)).pack())
            om.origin_changed = False
            om.clear_dirty()
        elif om.any_dirty():
            cost("net_tx.map_delta")
            ws.send_binary(MapDeltaPacket(head, tuple(om.dirty_cells())).pack())
            om.clear_dirty()
        else:
            return
        self.map_seq = (self.map_seq + 1) & 0xFFFFFFFF
