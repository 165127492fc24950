"""The simulation assembly: kernel + I2C bus + chips + world + network + firmware, from a scenario.

``build_robot(scenario)`` wires everything as on the real board and returns a :class:`Robot`;
``robot.run(until_ms)`` runs it. The scenario's host commands arrive as WebSocket frames at their
times (from host client 1, which connects when the robot's web server starts), its ``espnow``
entries as frames of a host dongle on the ESP-NOW air (``k.hw["espnow"]``), its ``serial``
entries as lines on the USB serial input, and its faults are armed on the bus.
"""

from __future__ import annotations

import shutil
import struct
import tempfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from devices import faults as F
from devices.bmi270 import BMI270
from devices.i2c_bus import I2CBus
from devices.ov2640 import OV2640
from devices.pca9685 import PCA9685
from devices.pmw3901 import PMW3901
from devices.sd_card import SdCard
from devices.spi_bus import SPIBus
from devices.tb6612 import TB6612
from devices.vl53l5cx import VL53L5CX
from emu.arduino import feed_serial
from emu.choice import Strategy
from emu.espnow_air import EspNowAir
from emu.hwcdc import HWCDC
from emu.kernel import Kernel
from emu.net import NetEndpoint
from emu.udp_net import UdpNet
from emu.watchdog import install_watchdogs
from robot.actuator_board import inject_midi, wire_actuators
from robot.espnow_dongle import Dongle
from services.config.robot_config import ROBOT_CONFIG
from services.drivers.ground_sensors_lib import DEFAULT_CS_PIN as GROUND_SENSOR_CS
from services.fixes import FirmwareFixes
from services.net.ws_codec import encode_control, encode_vector
from world.scenario import Scenario, default_scenario
from world.world import World

SHIPPED_CONFIG = Path(__file__).resolve().parent.parent / "services" / "config" / "shipped"
HOST_CLIENT = 1

#: device name in a scenario fault -> its I2C address (None: any device on the bus)
FAULT_TARGETS: dict[str, int | None] = {"bus": None, "bmi270": 0x68, "vl53l5cx": 0x29,
                                        "pca9685": 0x40}


@dataclass(frozen=True)
class BatteryModel:
    """A constant battery behind the board's divider (raw/4095 x 3.3 V x 2 + 0.18 V)."""

    volts: float = 3.95
    usb_present: bool = False

    def adc_raw(self) -> int:
        return max(0, min(4095, round((self.volts - 0.18) / 2 / 3.3 * 4095)))


@dataclass
class Robot:
    """Everything of one emulated robot."""

    kernel: Kernel
    world: World
    bus: I2CBus
    bmi270: BMI270
    vl53l5cx: VL53L5CX
    pca9685: PCA9685
    motors: TB6612
    net: NetEndpoint
    scenario: Scenario
    fixes: FirmwareFixes
    fs_root: Path
    app: Any = None
    _temp: str | None = field(default=None, repr=False)
    profile: str = "seed"  # the firmware build profile that ran (services/profiles.py)

    def run(self, until_ms: float | None = None) -> Robot:
        """Run (or continue) to ``until_ms`` (default: the scenario's duration)."""
        until = self.scenario.duration_ms if until_ms is None else until_ms
        if self.kernel._booted:
            self.kernel.run(until_ms=until)
        else:
            self.kernel.run(self.app, until_ms=until)
        self.world.advance_to(self.kernel.now_ns)
        return self

    def event_hash(self) -> str:
        """The kernel's event hash and the world's state now (the true pose, bit for bit): equal
        for runs that did the same, however they were sliced, and different when the world
        ended elsewhere."""
        p = self.world.pose()
        world = zlib.crc32(struct.pack("<3d", p.x_mm, p.y_mm, p.yaw_rad))
        return f"{self.kernel.event_hash()}-{world:08x}"

    def close(self) -> None:
        """End the tasks and remove a temporary LittleFS directory."""
        self.kernel.close()
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)
            self._temp = None


def _rail_listener(robot_parts: tuple[PCA9685, TB6612]) -> Any:
    pca, motors = robot_parts

    def on_enable(pin: int, level: int, t_ns: int) -> None:
        pca.set_power(bool(level), t_ns)  # the PCA9685 and the motor bridges hang on the rail
        motors.set_enabled(bool(level), t_ns)
    return on_enable


def make_fault(spec: Any) -> F.Fault:
    """A devices fault from a scenario FaultSpec."""
    if spec.device not in FAULT_TARGETS:
        raise ValueError(f"fault device {spec.device!r} is not one of {sorted(FAULT_TARGETS)}")
    addr = FAULT_TARGETS[spec.device]
    dur = None if spec.duration_ms is None else round(spec.duration_ms * 1e6)
    kw: dict[str, Any] = {"at_ns": spec.t_ns, "nth": spec.nth, "probability": spec.probability}
    if spec.count is not None:
        kw["count"] = spec.count
    elif spec.nth is None and spec.probability is None and dur is not None:
        kw["count"] = None  # every transaction in the window
    if spec.kind == F.POWER_LOSS:
        if addr is None:
            raise ValueError("a power_loss fault needs a device, not 'bus'")
        return F.Fault(F.POWER_LOSS, addr=addr, duration_ns=dur, **kw)
    if spec.kind == F.SDA_STUCK:  # duration_ms: how long the device holds SDA low
        return F.Fault(F.SDA_STUCK, addr=addr, duration_ns=dur, **kw)
    if dur is not None:
        kw["until_ns"] = spec.t_ns + dur
    return F.Fault(spec.kind, addr=addr, **kw)


def host_frame(command: Any, seq: int) -> bytes | str:
    """The WebSocket frame a host client sends for a timeline command."""
    kind = command.kind
    if kind == "vector":
        return encode_vector(seq, command.long, command.lat, command.rot)
    if kind == "control":
        return encode_control(seq, command.dir, command.speed)
    if kind == "text":
        return command.text
    raise ValueError(f"unknown timeline command kind {kind!r}")


def build_robot(scenario: Scenario | None = None, *, seed: int | None = None,
                fixes: FirmwareFixes | None = None, strategy: Strategy | None = None,
                monitors: Iterable[Any] = (), fs_root: str | Path | None = None,
                battery: BatteryModel | None = None, stop_on: str = "failure",
                profile: str | None = None, ground_sensors: bool = False,
                watchdogs: bool = True) -> Robot:
    """Build the whole emulated robot for ``scenario`` (default: the built-in one).

    ``profile`` names the firmware build (services/profiles.py); None takes the scenario's
    ``profile`` key, then the default. ``ground_sensors`` wires a PMW3901 on the SPI bus
    (``k.hw["spi2"]``) for GroundSensorsLib, which no firmware build starts; ``watchdogs``
    arms the chip's task and interrupt watchdogs (emu/watchdog.py).
    """
    from services.main import make_app
    from services.profiles import profile_of

    scenario = default_scenario() if scenario is None else scenario
    if seed is not None and seed != scenario.seed:
        scenario = replace(scenario, seed=seed)
    fixes = FirmwareFixes() if fixes is None else fixes
    prof = profile_of(profile if profile is not None else scenario.profile)
    battery = BatteryModel() if battery is None else battery
    k = Kernel(seed=scenario.seed, strategy=strategy, monitors=monitors, stop_on=stop_on)
    if watchdogs:
        install_watchdogs(k)  # TWDT 5 s on IDLE0 and subscribed tasks, IWDT 300 ms
    world = World(scenario)
    bus = I2CBus("i2c0", sda_pin=ROBOT_CONFIG.pins.i2c_sda, scl_pin=ROBOT_CONFIG.pins.i2c_scl)
    bmi = BMI270(world, rng=k.rng("bmi270"))
    tof = VL53L5CX(world, rng=k.rng("vl53l5cx"), freq_mode=scenario.tof.freq_mode)
    pca = PCA9685()
    motors = TB6612(pca, world)
    for dev in (bmi, tof, pca):
        bus.attach_device(dev)
    bus.attach(k)
    armed = []  # the scenario's faults as armed, in order (the run summary reports them)
    for i, spec in enumerate(scenario.faults):
        try:
            armed.append(bus.add_fault(make_fault(spec)))
        except ValueError as e:
            raise ValueError(f"faults[{i}] ({spec.device} {spec.kind} at {spec.t_ms} ms): "
                             f"{e}") from e
    k.hw["faults"] = armed
    net = NetEndpoint(k)
    net.auto_connect.append(HOST_CLIENT)
    air = EspNowAir(k)  # the ESP-NOW air: heard by the robot only in ESP-NOW mode
    k.hw.update({"i2c0": bus, "world": world, "net": net, "espnow": air, "udp": UdpNet(k),
                 "camera": OV2640(world),
                 "sdcard": SdCard(scenario.sdcard.inserted, scenario.sdcard.size_mb)})
    sp = scenario.serial
    k.hw["hwcdc"] = HWCDC(sp.host_attached, sp.drain_bytes_per_s, sp.tx_buffer_bytes)
    if sp.host_attached:
        battery = replace(battery, usb_present=True)  # the host powers VBUS (GPIO1 high)
    pins = k.pins
    board = ROBOT_CONFIG.pins
    pins.set_analog(board.bat_adc, battery.adc_raw)
    pins.set_driver(board.usb_detect, lambda: 1 if battery.usb_present else 0)
    pins.set_driver(board.sleep_toggle, lambda: 1)  # the switch stands at RUN (high)
    pins.add_listener(board.sys_enable, _rail_listener((pca, motors)))
    temp = None
    if fs_root is None:
        temp = tempfile.mkdtemp(prefix="bugbot-littlefs-")
        fs_root = temp
    fs_root = Path(fs_root)
    cfg = fs_root / "config"
    if not cfg.exists():
        cfg.mkdir(parents=True)
        for f in sorted(SHIPPED_CONFIG.glob("*.cfg")):
            shutil.copyfile(f, cfg / f.name)
    if ground_sensors:  # GroundSensorsLib's PMW3901 on SPI; the firmware never starts it
        spi = SPIBus()
        spi.attach_device(PMW3901(world, GROUND_SENSOR_CS))
        spi.attach(k)
        k.hw["spi2"] = spi
    dongle = k.hw["espnow_dongle"] = Dongle(air, lambda: k.locals.get("firmware"))
    midi = wire_actuators(k)  # LEDC, RMT, the WS2812 on GPIO4, the AppleMIDI host
    for i, entry in enumerate(scenario.timeline):
        kind = entry.command.kind
        if kind == "espnow":  # a host dongle's frame, built at its time
            dongle.schedule(entry.command, entry.t_ms)
        elif kind == "midi":  # a host's message on the AppleMIDI session
            inject_midi(midi, entry.command, entry.t_ms)
        elif kind == "serial":  # a line typed into the USB serial shell
            feed_serial(k, entry.command.text + "\n", at_ms=entry.t_ms)
        else:
            net.inject(host_frame(entry.command, i + 1), HOST_CLIENT, at_ms=entry.t_ms)
    app = make_app(fixes, str(fs_root), profile=prof.name)
    return Robot(k, world, bus, bmi, tof, pca, motors, net, scenario, fixes, fs_root, app,
                 temp, prof.name)
