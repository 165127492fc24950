"""The CV consumers other than AprilTag, as far as they are ported: selection and activation.

svc-vision.md section 6. BlobService, ContourService, TinyMLService and FaceDetectService are
not ported as image processing. What a host can observe is ported: selecting one of them stops
AprilTag output (it becomes the camera consumer; face switches the camera to RGB565 and back);
TinyML without the model file (the shipped state) logs and stays inert, FaceDetect without its
model files ignores every frame after turning exposure/gain automation on. Blob and Contour take
their frames with no results and without their CPU time (their results only fill on-robot script
caches in Wi-Fi mode).
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial
from emu.esp_camera import esp_camera_sensor_get

MODES = {"blob": ("GRAYSCALE", "QQVGA"), "contour": ("GRAYSCALE", "QQVGA"),
         "tinyml": ("GRAYSCALE", "QQVGA"), "face": ("RGB565", "QQVGA")}
CV_NAMES = ("apriltag", "blob", "contour", "tinyml", "face", "none")


class InertConsumer:
    """A consumer whose per-frame work is not ported (see the module docstring)."""

    def __init__(self, name: str) -> None:
        if name not in MODES:
            raise ValueError(f"unknown CV consumer {name!r}; known: {', '.join(MODES)}")
        self.name = name
        self.frames = 0

    def camera_mode(self) -> tuple[str, str]:
        """The mode the consumer declares."""
        return MODES[self.name]

    def on_activate(self) -> None:
        """TinyML without a model logs; FaceDetect turns AEC/AGC on (sensor initialised)."""
        if self.name == "tinyml":
            Serial.println("[TinyML] no model loaded — call loadModel() first")
        elif self.name == "face":
            s = esp_camera_sensor_get()
            if s is not None:
                s.set_exposure_ctrl(1)
                s.set_gain_ctrl(1)
                Serial.println("[Face] AEC/AGC enabled for face detection")

    def on_deactivate(self) -> None:
        """Nothing to free in the inert state."""

    def on_frame(self, fb: Any) -> None:
        """The frame is taken and ignored."""
        self.frames += 1
