"""LidarProjector: the ToF grid projected to world-frame 3D points with the PoseBus pose.

svc-lidar-pose.md section 4 (LidarProjector.cpp). `compute_world_points32` copies the grid
(LidarService's spinlock snapshot) and the PoseBus pose, rotates the sensor offset by the robot
yaw, and projects row 3 only (the loop runs rows 3..3, whatever the header says): for each column
c the output index is 24 + c; ranges outside 50..2500 mm and heights outside 50..1500 mm leave
the index zero. Indices 0..23 are never written (the caller's contents survive). The grid may be
one frame older than the pose: nothing aligns them. Not constructed by main.cpp (the `seed`
profile runs it in net_tx).
"""

from __future__ import annotations

import math
from typing import Any

from services.costs import cost

ROW = 3
ZONES = 64
MIN_RANGE_MM = 50
MAX_RANGE_MM = 2500
MIN_Z_MM = 50.0
MAX_Z_MM = 1500.0
POINTS = 32


class LidarProjector:
    """Grid + pose -> up to 32 world points (LidarProjector.h)."""

    def __init__(self, lidar: Any, bus: Any) -> None:
        self.lidar = lidar
        self.bus = bus
        self._grid = [0] * ZONES

    def compute_world_points32(self, xw: list[float], yw: list[float], zw: list[float],
                               mask: list[int]) -> bool:
        """Fill indices 24..31 of xw/yw/zw from row 3; mask[0] gets the valid bits."""
        g = self._grid
        if not self.lidar.get_grid(g):
            mask[0] = 0
            return False
        p = self.bus.get()
        lib = self.lidar.lib
        cal = lib.cal
        cost("projector.points")
        yaw = p.yaw_rad
        c, s = math.cos(yaw), math.sin(yaw)
        ox = c * cal.x_off_mm - s * cal.y_off_mm
        oy = s * cal.x_off_mm + c * cal.y_off_mm
        m = 0
        th = lib.elevation_rad(ROW)
        if th >= 0.0:
            ct, st = math.cos(th), math.sin(th)
            heading = yaw + math.radians(cal.yaw_off_deg)
            ch, sh = math.cos(heading), math.sin(heading)
            for col in range(8):
                k = 24 + col
                d = g[ROW * 8 + col]
                if d < MIN_RANGE_MM or d > MAX_RANGE_MM:
                    xw[k] = yw[k] = zw[k] = 0.0
                    continue
                a = lib.azimuth_rad(col)
                sx, sy, sz = d * ct * math.cos(a), d * ct * math.sin(a), d * st
                px, py = ch * sx - sh * sy, sh * sx + ch * sy
                z = cal.z_off_mm + sz
                if z < MIN_Z_MM or z > MAX_Z_MM:
                    xw[k] = yw[k] = zw[k] = 0.0
                    continue
                xw[k] = p.x_mm + ox + px
                yw[k] = p.y_mm + oy + py
                zw[k] = z
                m |= 1 << k
        mask[0] = m
        return m != 0
