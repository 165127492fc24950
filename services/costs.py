"""CPU cost annotations of the firmware port: one table per service, as data, and `cost(name)`.

Python code takes no virtual time; these figures make the CPU time the real code spends visible
to the scheduler (preemption, contention, jitter). I2C transfers, Wi-Fi and flash waits are not
in here: the bus model and the delays charge those. Unless a source says otherwise a figure is an
estimate for the ESP32-S3 at 240 MHz (Xtensa LX7 with single-precision FPU, code and data in
cache), from an instruction count of the C it stands for; the spread is the jitter choice point.
"""

from __future__ import annotations

from dataclasses import dataclass

from emu.freertos import cpu_us

EST = "estimate at 240 MHz"


@dataclass(frozen=True)
class Cost:
    """One annotated code path: nominal microseconds, jitter spread, what it is, the source."""

    us: float
    jitter_us: int
    what: str
    source: str = EST


COSTS: dict[str, Cost] = {
    # OdomService / BMI270Driver (svc-motion-odom.md section 1)
    "odom.integrate": Cost(6.0, 1, "read_yaw_deg math: spike gate, IIR, two-tier bias estimator, "
                           "integral, wrap into [0, 360) (~1,400 cycles)"),
    "odom.publish": Cost(1.0, 0, "deg -> rad and the Pose2D copy between PoseBus get and update "
                         "(~240 cycles)"),
    # MotionService / MotionLib (section 2, 3)
    "motion.set_command": Cost(2.0, 0, "setCommandVec: three clamps, stores, millis(), the "
                               "notify call (in the caller's task)"),
    "motion.control": Cost(20.0, 3, "one motion iteration before the bus: cosf/sinf for field "
                           "centric, wrap180, yaw-rate EMA, heading PD with response scaling, "
                           "slew of three axes (~4,800 cycles)"),
    "motion.drive_mix": Cost(4.0, 1, "MotionLib::drive mix, scaling and 12 lroundf duty "
                             "conversions (I2C excluded)"),
    # LidarService / LidarLib (svc-lidar-pose.md section 3)
    "lidar.parse": Cost(120.0, 10, "ULD result parse (byte-swap of the ~1.4 KB block, 64-zone "
                        "unpack) and LidarLib's status filter, inside the I2C lock"),
    "lidar.publish": Cost(8.0, 1, "4-value strip and the 64-zone grid copy into the shared "
                          "buffer inside the spinlock (~1,900 cycles)"),
    # WiFiService net_tx and WebWS (svc-vision.md section 8, protocol-ws.md section 2)
    "net_tx.pose": Cost(15.0, 2, "PoseBus copy, yaw to degrees, 20-byte packet build"),
    "net_tx.battery": Cost(60.0, 5, "battery ADC one-shot read and snprintf of "
                           "{\"battery_volts\":%.2f}"),
    "ws.send_binary": Cost(40.0, 5, "AsyncWebSocket::binaryAll: shared buffer allocation and one "
                           "queue entry per client (lwIP sends later in async_tcp)"),
    "ws.send_text": Cost(40.0, 5, "AsyncWebSocket::textAll, as binaryAll"),
    "ws.rx_binary": Cost(8.0, 1, "frame-info checks, length/magic switch, float unpack, callback"),
    "ws.rx_text": Cost(30.0, 5, "payload copy + NUL, strstr-based dispatch over ~15 keys "
                       "(WebWS.cpp:6-28, main.cpp:750-792)"),
    "ws.event": Cost(10.0, 2, "connect/disconnect: client counter, cleanupClients, callback"),
    # seed profile: LidarProjector, OccupancyMap in net_tx (svc-lidar-pose.md sections 4, 5)
    "projector.points": Cost(25.0, 3, "computeWorldPoints32: pose copy, two rotations and 8 "
                             "zones of cosf/sinf products (~6,000 cycles)"),
    "net_tx.scan3d": Cost(8.0, 1, "scan3D packet build, up to 32 x 12 bytes"),
    "occmap.mark_ray": Cost(6.0, 1, "markRay: two cell conversions and a Bresenham walk of "
                            "~10-40 cells with the dirty bitmap (~1,400 cycles)"),
    "occmap.ray_step": Cost(0.1, 0, "one markRay loop iteration past the 128 a walk across the "
                            "grid can take (a NaN or far hit point): bounds test, two compares, "
                            "three adds (~24 cycles)"),
    "net_tx.map_full": Cost(60.0, 5, "map packet: 33-byte header and a 4 KiB cell copy"),
    "net_tx.map_delta": Cost(30.0, 5, "delta packet: a scan of the 512-byte dirty bitmap and "
                             "one triplet per dirty cell"),
    # seed profile: PoseService (svc-lidar-pose.md section 6)
    "pose.cycle": Cost(12.0, 2, "one EKF cycle without measurements: millis, predict, the "
                       "tag-pending copy in tagMux_, soft-wall and trigger checks (~2,900 "
                       "cycles)"),
    "pose.update": Cost(1.5, 0, "one scalar EKF update: P h, S, gain, state and the upper "
                        "triangle (~40 float operations)"),
    "pose.scan_beam": Cost(4.0, 1, "one scan-to-map beam: cosf, rayCast (4 divisions), the "
                           "Jacobian and its update (~1,000 cycles)"),
    # CameraService, AprilTagService, CameraAPI, CalibService (svc-vision.md 3-5)
    "cam.frame": Cost(15.0, 2, "one capture-loop pass around a frame: the mode/size checks, "
                      "the cache invalidation of 19,200 bytes (~300 cache lines) and the consumer "
                      "call"),
    "apriltag.detect": Cost(20000.0, 2000, "ArucoLite on a whole 160x120 frame: the 8x8-cell "
                            "threshold sums, the run-segment scan of 19,200 pixels and the "
                            "candidate grouping; the figure is the 'tens of ms' onFrame duration "
                            "firmware-locking.md H1 gives", "firmware-locking.md H1 (tens of ms)"),
    "apriltag.per_marker": Cost(1500.0, 200, "per detected marker: edge fitting, sub-pixel "
                                "corners, the 6x6 sampling and the 30-code x 4-rotation match, "
                                "geometry, smoothing"),
    "camapi.jpeg": Cost(6000.0, 800, "frame2jpg of a 160x120 grayscale frame in software "
                        "(esp32-camera's JPEG encoder, ~1.4 Mcycles)"),
    "calib.tick": Cost(4.0, 1, "one calibration tick: the tag copy in tagMux_, phase "
                       "switch, PoseBus read and the body-frame command"),
    # loopTask (firmware-tasks.md section 6)
    "loop.body": Cost(12.0, 2, "one loop() pass with nothing to do: Serial.available, millis "
                      "comparisons, rail gating, housekeeping timers"),
    "loop.battery_read": Cost(30.0, 3, "analogRead on ADC1 and the divider conversion"),
    # setup (firmware-tasks.md section 4) and the serial shell
    "setup.config_load": Cost(6000.0, 500, "LittleFS mount and read + parse of the four config "
                              "files (~1 ms flash read per file, estimate)"),
    "flash.write_file": Cost(12000.0, 2000, "writing one config file (one 4 KiB block erase + "
                             "program on SPI NOR flash, typical 10-15 ms)"),
    # EspNowService (protocol-ws.md section 6)
    "espnow.rx_copy": Cost(3.0, 0, "receive callback: length check, memcpy of <= 250 bytes into "
                           "the ring slot, head index store (Wi-Fi core)"),
    "espnow.frame": Cost(12.0, 2, "one frame in loopTask: slot copy, header/device/key checks, "
                         "the type switch and the command's setter"),
    "espnow.send": Cost(20.0, 3, "one esp_now_send: frame build and the driver's queueing"),
    "espnow.tick": Cost(2.0, 0, "tick with nothing to do: ring indices, three timer checks"),
    "espnow.radio_up": Cost(2000.0, 200, "WiFi.mode(STA), power save off, channel set, "
                            "esp_now_init and the broadcast peer (driver start, estimate)"),
    # BlobService / ContourService (svc-vision.md sections 6.1, 6.2): per processed frame
    "blob.frame": Cost(4500.0, 500, "one 160x120 frame: the 256-bin histogram and Otsu's 256 "
                       "splits, the threshold pass, union-find labelling with path compression "
                       "(left and upper neighbours) and the statistics pass (~1.1 M cycles)"),
    "contour.frame": Cost(3500.0, 300, "one 160x120 frame: the 3x3 Sobel on 18,644 interior "
                          "pixels (12 loads, 10 adds, 2 abs, a compare and a store each) and "
                          "the border clear (~0.85 M cycles)"),
}
"""Every annotated path: name -> cost."""


def cost(name: str, times: int = 1) -> None:
    """Charge the CPU time of the code path ``name`` (run ``times`` times) to the calling task."""
    c = COSTS[name]
    cpu_us(c.us * times, c.jitter_us)
