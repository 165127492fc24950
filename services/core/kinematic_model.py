"""KinematicModel.h: calibration constants of the linear drive model (no consumer in this build)."""

from __future__ import annotations

from dataclasses import dataclass

from services.config.c_numbers import f32


@dataclass
class KinematicModel:
    """Speeds per unit command: mm/s forward, mm/s lateral (+right), rad/s rotation (+CCW)."""

    k_lin_fwd_mm_s: float = 0.0
    k_lin_lat_mm_s: float = 0.0
    k_rot_rad_s: float = 0.0
    calibrated: bool = False

    def predict(self, longitudinal: float, lateral: float,
                rotational: float) -> tuple[float, float, float]:
        """Intended model: (v_fwd, v_lat, omega) = (k_fwd*L, k_lat*T, k_rot*R)."""
        return (f32(self.k_lin_fwd_mm_s * longitudinal), f32(self.k_lin_lat_mm_s * lateral),
                f32(self.k_rot_rad_s * rotational))
