"""The robot's rigid body in pymunk: chassis and four omni wheels in the X layout (world-robot.md).

Units: mm, kg, s. Mass and moment of inertia are those of the chassis box and the wheels.
"""

from __future__ import annotations

import math

import pymunk

CHASSIS_MM = (120.0, 120.0, 40.0)  # length (x), width (y), height
CHASSIS_KG = 0.35
WHEEL_RADIUS_MM = 30.0
WHEEL_WIDTH_MM = 20.0
WHEEL_KG = 0.03
# motor order BR, FR, BL, FL: body position (x forward, y left) in mm
WHEEL_POSITIONS_MM: tuple[tuple[float, float], ...] = ((-50, -50), (50, -50), (-50, 50), (50, 50))
WHEEL_AXLE_DEG = 45.0  # each axle is turned 45 degrees to the body axes (along the radius)


def _wheel_vertices(x: float, y: float) -> list[tuple[float, float]]:
    """Top-view rectangle of a wheel: diameter along the rolling direction (tangential)."""
    radial = math.atan2(y, x)  # the axle points along the radius in the X layout
    ax, ay = math.cos(radial), math.sin(radial)  # axle direction
    rx, ry = -ay, ax  # rolling direction
    hl, hw = WHEEL_RADIUS_MM, WHEEL_WIDTH_MM / 2
    return [(x + sr * hl * rx + sa * hw * ax, y + sr * hl * ry + sa * hw * ay)
            for sr, sa in ((1, 1), (-1, 1), (-1, -1), (1, -1))]


def outline() -> list[tuple[float, float]]:
    """Top-view outline for collisions: the convex hull of the chassis and the wheels (one shape
    instead of five keeps contact solving cheap; the wheels stick out at the corners)."""
    hx, hy = CHASSIS_MM[0] / 2, CHASSIS_MM[1] / 2
    points = [(hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy)]
    for wx, wy in WHEEL_POSITIONS_MM:
        points += _wheel_vertices(wx, wy)
    return [(p.x, p.y) for p in pymunk.Poly(None, points).get_vertices()]


def inertia() -> tuple[float, float]:
    """Mass (kg) and moment of inertia (kg mm^2) of the chassis box and four wheel boxes."""
    mass = CHASSIS_KG + 4 * WHEEL_KG
    moment = pymunk.moment_for_box(CHASSIS_KG, CHASSIS_MM[:2])
    for wx, wy in WHEEL_POSITIONS_MM:
        moment += pymunk.moment_for_poly(WHEEL_KG, _wheel_vertices(wx, wy))
    return mass, moment


def make_robot(space: pymunk.Space, x: float, y: float, yaw: float,
               friction: float) -> pymunk.Body:
    """Create the robot body at a pose and add it to `space`."""
    mass, moment = inertia()
    body = pymunk.Body(mass, moment)
    shape = pymunk.Poly(body, outline())
    shape.friction = friction
    body.position = (x, y)
    body.angle = yaw
    space.add(body, shape)
    return body
