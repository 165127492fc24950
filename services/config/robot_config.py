"""Compile-time configuration: RobotConfig (RobotConfig.h) and hard-coded values acting as config.

Source: firmware-config.md section 6. Everything here is a frozen constant; nothing is read from
flash. Fields marked unused in the spec are kept so that a firmware reader finds every name.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Pins:
    """GPIO assignments of the XIAO ESP32-S3 Sense board (RobotConfig.h pins)."""

    i2c_sda: int = 5
    i2c_scl: int = 6
    sys_enable: int = 43  # peripheral power rail, active high
    usb_detect: int = 1  # high = USB present
    bat_adc: int = 3  # battery = raw/4095 * 3.3 V * 2 + 0.18 V
    sleep_toggle: int = 2  # low = SLEEP, pull-up; wake on high
    int_in: int = 44  # only floated before sleep
    rgb_led_data: int = 4  # one WS2812, GRB, 800 kHz
    buzzer_pwm: int = 7  # LEDC PWM 10-bit, 2 kHz initial
    servo2_pwm: int = 8
    servo1_pwm: int = 9


@dataclass(frozen=True)
class RobotConfig:
    """RobotConfig.h: pins, bus and task rates."""

    pins: Pins = field(default_factory=Pins)
    i2c_hz: int = 400_000
    i2c_timeoutms: int = 100
    odom_hz: int = 200  # odom period 1000/200 = 5 ms (the OdomService header default 250 is unused)
    lidar_row: int = 1  # row used for the 4-value strip
    lidar_hz: int = 30  # lidar task period 33 ms and requested sensor rate
    diag_hz: int = 10  # unused
    udp_hz: int = 50  # unused
    low_power_poll_ms: int = 250  # unused
    low_power_cpu_mhz: int = 80  # unused


ROBOT_CONFIG = RobotConfig()
"""The single compile-time instance (`RobotConfig` in the firmware)."""


@dataclass(frozen=True)
class SystemConsts:
    """CPU, serial and server ports (main.cpp:564, :586, :811; WebWS.h:113-114)."""

    cpu_mhz: int = 240
    serial_baud: int = 115_200  # fixed; the serial_baud config key is ignored
    web_port: int = 80
    ws_path: str = "/ws"
    camera_port: int = 81
    fs_mount_point: str = "/littlefs"
    fs_partition_label: str = "spiffs"
    fs_max_open_files: int = 10


@dataclass(frozen=True)
class BoardPowerConsts:
    """Battery ADC conversion (BoardPowerLib.h:44-48): V = raw/4095 * vref * divider + offset."""

    adc_full_scale: int = 4095
    vref_v: float = 3.3
    divider: float = 2.0
    offset_v: float = 0.18


@dataclass(frozen=True)
class Pca9685Consts:
    """Motor PWM chip and channel map (MotionService.cpp:71-95), motors BR, FR, BL, FL."""

    address: int = 0x40
    pwm_hz: int = 950
    max_duty: float = 1.0
    pwm_channels: tuple[int, int, int, int] = (7, 1, 8, 15)
    in1_channels: tuple[int, int, int, int] = (5, 4, 12, 13)
    in2_channels: tuple[int, int, int, int] = (6, 2, 9, 14)


@dataclass(frozen=True)
class HeadingHoldConsts:
    """Heading-hold internals (MotionService.cpp:104-112)."""

    min_translation: float = 0.18
    yaw_deadband_deg: float = 1.8
    correction_limit: float = 0.18
    response_target_dps: float = 120.0


@dataclass(frozen=True)
class Bmi270Consts:
    """BMI270 driver constants (BMI270Driver.cpp:17-48, :92-150; OdomService.cpp:39)."""

    address: int = 0x68
    boot_bias_samples: int = 300
    boot_bias_gate_dps: float = 2.0
    boot_bias_min_good_fraction: float = 0.25
    jump_reject_dps: float = 50.0
    gap_guard_s: float = 0.05
    yaw_inverted: bool = True


@dataclass(frozen=True)
class Vl53l5cxConsts:
    """ToF sensor constants (LidarService.cpp:14-31; LidarLib.cpp:96-118)."""

    address: int = 0x29
    resolution: int = 64  # 8x8
    fov_deg: float = 60.0
    mount_offset_x_mm: float = 40.0
    mount_offset_z_mm: float = 50.0
    azimuth_scale: float = 0.5
    valid_status: tuple[int, int] = (5, 9)


@dataclass(frozen=True)
class CameraConsts:
    """Camera wiring and defaults (CameraService.cpp:25-103; ICVConsumer.h:16-24)."""

    xclk_pin: int = 10
    xclk_hz: int = 24_000_000
    sccb_sda: int = 40
    sccb_scl: int = 39
    data_pins_d7_to_d0: tuple[int, ...] = (48, 11, 12, 14, 16, 18, 17, 15)
    vsync: int = 38
    href: int = 47
    pclk: int = 13
    frame_buffers: int = 2
    jpeg_quality: int = 12
    width: int = 160
    height: int = 120


@dataclass(frozen=True)
class AprilTagConsts:
    """AprilTag settings (main.cpp:796; AprilTagService.cpp:3, :16-20, :179-183)."""

    family: str = "16h5"
    tag_size_mm: float = 37.5
    hfov_deg: float = 66.0
    ws_min_interval_ms: int = 200
    ema_reset_ms: int = 2000


@dataclass(frozen=True)
class TelemetryConsts:
    """net_tx timings (WiFiService.cpp:204-240)."""

    battery_period_ms: int = 10_000
    sta_reconnect_check_ms: int = 30_000
    loop_ms: int = 5


@dataclass(frozen=True)
class LoopTimings:
    """Arduino loop timings (main.cpp:105, :171-184, :459-501, :1150-1180)."""

    battery_led_update_ms: int = 20
    breathing_period_ms: int = 2500
    ws_grace_ms: int = 3000
    power_log_ms: int = 20_000
    low_battery_v: float = 3.5
    low_battery_log_ms: int = 60_000
    sleep_debounce_ms: int = 80


@dataclass(frozen=True)
class MidiConsts:
    """AppleMIDI mapping (MidiService.cpp:12-40)."""

    session_name: str = "BugBot"
    udp_port: int = 5004
    buzzer_channel: int = 1
    motion_channel: int = 2
    motion_ccs: tuple[int, int, int] = (20, 21, 22)
    led_channel: int = 1
    led_ccs: tuple[int, int, int, int] = (30, 31, 32, 33)
    servo_channel: int = 4
    servo_ccs: tuple[int, int] = (40, 41)
    motion_timeout_ms: int = 350


@dataclass(frozen=True)
class EspNowConsts:
    """ESP-NOW session timings (EspNowService.h:73, :131-134)."""

    beacon_ms: int = 1000
    deadman_ms: int = 500
    lease_ms: int = 10_000
    auth_fail_gap_ms: int = 1000
    mailbox_depth: int = 8


SYSTEM = SystemConsts()
BOARD_POWER = BoardPowerConsts()
PCA9685 = Pca9685Consts()
HEADING_HOLD = HeadingHoldConsts()
BMI270 = Bmi270Consts()
VL53L5CX = Vl53l5cxConsts()
CAMERA = CameraConsts()
APRILTAG = AprilTagConsts()
TELEMETRY = TelemetryConsts()
LOOP_TIMINGS = LoopTimings()
MIDI = MidiConsts()
ESPNOW = EspNowConsts()
