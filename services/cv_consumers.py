"""The CV consumers other than AprilTag: selection, activation, and the inert ones.

svc-vision.md section 6. `make_consumer(name)` gives the consumer a `{"cv": name}` selects.
Blob and Contour do their image work (services/cv_blob_contour.py). TinyMLService and
FaceDetectService are ported in their shipped state only: selecting one stops AprilTag output
(it becomes the camera consumer; face switches the camera to RGB565 and back); TinyML without
the model file logs and stays inert, FaceDetect without its model files ignores every frame
after turning exposure/gain automation on.
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial
from emu.esp_camera import esp_camera_sensor_get
from services.cv_blob_contour import BlobService, ContourService

MODES = {"blob": ("GRAYSCALE", "QQVGA"), "contour": ("GRAYSCALE", "QQVGA"),
         "tinyml": ("GRAYSCALE", "QQVGA"), "face": ("RGB565", "QQVGA")}
CV_NAMES = ("apriltag", "blob", "contour", "tinyml", "face", "none")


def make_consumer(name: str) -> Any:
    """The consumer object for a `{"cv": name}` other than apriltag and none."""
    if name == "blob":
        return BlobService()
    if name == "contour":
        return ContourService()
    return InertConsumer(name)


class InertConsumer:
    """TinyML or FaceDetect in their shipped state, without models (see the module docstring);
    for blob or contour it takes the frames without processing (make_consumer gives the real
    ones)."""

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
