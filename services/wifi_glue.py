"""WiFiGlue: WiFiLib's data callbacks served from PoseBus and LidarProjector.

The seed architecture's adapter (seed layer map: "WiFiLib callbacks -> PoseBus /
LidarProjector"). The pose getter copies the PoseBus pose (x, y in mm, yaw in degrees). The
lidar getter returns false when there is no LidarProjector, as the firmware's does
(svc-lidar-pose.md section 0: nothing constructs the projector, WiFiGlue.h:15); with one (the
seed profile) it fills LidarPkt's row, valid mask, rate and the eight world points of the
projector's row 3 (indices 24..31 of computeWorldPoints32). WiFiGlue.cpp prints nothing
(serial-log.md).
"""

from __future__ import annotations

import math
from typing import Any

from services.lidar_projector import ROW
from services.wifi_lib import WiFiLib

POINTS = 32
FIRST = ROW * 8  # the projector writes row 3 at indices 24..31


class WiFiGlue:
    """Adapter between WiFiLib's callbacks and the robot's pose and LiDAR services."""

    def __init__(self, lib: WiFiLib, pose_bus: Any, projector: Any = None,
                 lidar: Any = None) -> None:
        self.lib = lib
        self.pose_bus = pose_bus
        self.projector = projector
        self.lidar = lidar
        self._xw = [0.0] * POINTS
        self._yw = [0.0] * POINTS
        self._zw = [0.0] * POINTS

    def begin(self, udp_hz: int) -> bool:
        """Install the two getters and start WiFiLib's UDP tasks."""
        self.lib.set_callbacks(self.get_pose, self.get_lidar)
        return self.lib.begin_udp(udp_hz)

    def get_pose(self, out: list[float]) -> bool:
        """x_mm, y_mm, yaw_deg of the PoseBus pose."""
        p = self.pose_bus.get()
        out[0], out[1], out[2] = p.x_mm, p.y_mm, math.degrees(p.yaw_rad)
        return True

    def get_lidar(self, out: list[Any]) -> bool:
        """row, vmask, hz, xw[8], yw[8] from the projector; false without one or no points."""
        if self.projector is None:
            return False
        mask = [0]
        if not self.projector.compute_world_points32(self._xw, self._yw, self._zw, mask):
            return False
        out[0] = ROW
        out[1] = (mask[0] >> FIRST) & 0xFF
        out[2] = self.lidar.hz() if self.lidar is not None else 0
        out[3] = self._xw[FIRST:FIRST + 8]
        out[4] = self._yw[FIRST:FIRST + 8]
        return True
