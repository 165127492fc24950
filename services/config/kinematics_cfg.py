"""/config/kinematics.cfg, CalibService's own file (CalibService.cpp:15-47); not ConfigService.

Its parser differs from ConfigService's: per line trim, split at the first '=', the key is NOT
trimmed, the value goes through atof, there is no comment handling, lines without '=' and
unknown keys are skipped silently. Written with 3, 3 and 6 decimals and `calibrated=1`.
"""

from __future__ import annotations

from dataclasses import replace

from services.config.c_numbers import c_trim, f32, scan_double
from services.config.littlefs import LittleFS
from services.core.kinematic_model import KinematicModel

KINEMATICS_PATH = "/config/kinematics.cfg"
FIELDS = {"k_lin_fwd": "k_lin_fwd_mm_s", "k_lin_lat": "k_lin_lat_mm_s", "k_rot": "k_rot_rad_s"}


def parse_kinematics(data: bytes, model: KinematicModel | None = None) -> KinematicModel:
    """Apply the file's lines to a copy of `model` (default: zeros, not calibrated)."""
    out = replace(model) if model is not None else KinematicModel()
    for raw in data.split(b"\n"):
        line = c_trim(raw.decode("utf-8", "surrogateescape"))
        eq = line.find("=")
        if eq < 0:
            continue
        key, value = line[:eq], f32(float(scan_double(line[eq + 1:]).value))
        if key in FIELDS:
            setattr(out, FIELDS[key], value)
        elif key == "calibrated":
            out.calibrated = value != 0
    return out


def format_kinematics(model: KinematicModel) -> bytes:
    """The file CalibService writes after a successful calibration."""
    return (f"k_lin_fwd={model.k_lin_fwd_mm_s:.3f}\nk_lin_lat={model.k_lin_lat_mm_s:.3f}\n"
            f"k_rot={model.k_rot_rad_s:.6f}\ncalibrated=1\n").encode()


def load_kinematics(fs: LittleFS, model: KinematicModel) -> bool:
    """loadFromFlash: parse the file into `model` in place; returns the calibrated flag."""
    data = fs.read_bytes(KINEMATICS_PATH)
    if data is None:
        return False
    parsed = parse_kinematics(data, model)
    for name in ("k_lin_fwd_mm_s", "k_lin_lat_mm_s", "k_rot_rad_s", "calibrated"):
        setattr(model, name, getattr(parsed, name))
    return model.calibrated


def save_kinematics(fs: LittleFS, model: KinematicModel) -> bool:
    """saveToFlash: overwrite the file; false if it cannot be written."""
    f = fs.open(KINEMATICS_PATH, "w")
    if f is None:
        return False
    data = format_kinematics(model)
    with f:
        return f.write(data) == len(data)
