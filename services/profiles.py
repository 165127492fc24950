"""Firmware build profiles: which of the seed's services a boot starts.

The public firmware's main.cpp does not construct PoseService, LidarProjector or OccupancyMap
(svc-lidar-pose.md section 0, firmware-tasks.md section 8); the seed architecture runs all five
data flows. `seed` (the default) starts everything the seed describes; `shipped` starts exactly
what main.cpp starts; `seed-udp` adds the seed's legacy UDP telemetry (WiFiLib, WiFiGlue), which
the firmware compiles but never starts. The table is data: each profile lists what it adds.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FirmwareProfile:
    """One build: its name, what it starts beyond main.cpp, and a one-line description."""

    name: str
    pose_service: bool
    lidar_projector: bool
    occupancy_map: bool
    doc: str
    legacy_udp: bool = False  # WiFiLib + WiFiGlue's UDP telemetry (udp_messages_enabled=1)
    sd_card: bool = False  # SDCardDriver's mount at boot when log_to_sd=1 (the seed's optional SD)


PROFILES: dict[str, FirmwareProfile] = {p.name: p for p in (
    FirmwareProfile("seed", True, True, True,
                    "the seed architecture: PoseService EKF (task 'pose'), tags to PoseService "
                    "and the yaw anchor, LidarProjector and OccupancyMap in net_tx with the "
                    "scan3D and map packets; the optional SD card mount when log_to_sd=1",
                    sd_card=True),
    FirmwareProfile("shipped", False, False, False,
                    "exactly what the public main.cpp starts: no PoseService, LidarProjector "
                    "or OccupancyMap; PoseBus x/y stay 0"),
    FirmwareProfile("seed-udp", True, True, True,
                    "the seed plus its legacy UDP telemetry: WiFiLib's udp_rx/udp_tx tasks "
                    "sending PosePkt/LidarPkt through WiFiGlue (when udp_messages_enabled=1)",
                    legacy_udp=True, sd_card=True),
)}
"""The profiles by name."""

DEFAULT_PROFILE = "seed"


def profile_of(name: str | None) -> FirmwareProfile:
    """The profile called ``name`` (None: the default); a clear error for an unknown name."""
    key = DEFAULT_PROFILE if name is None else name
    p = PROFILES.get(key)
    if p is None:
        raise ValueError(f"unknown firmware profile {key!r}; known: {', '.join(PROFILES)}")
    return p
