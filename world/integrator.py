"""Moves the robot body through fixed steps: pymunk when contact is possible, plain kinematics
in free space, nothing at rest.

Both moving paths follow pymunk's order within a step (positions advance with the previous step's
velocity, then the drive's velocity is reached through a force and contacts are solved), so they
trace the same path. Free space means the robot's bounding circle stays clear of every wall and
obstacle over the distance actually moved, which saves the cost of the pymunk wrappers wherever
nothing can be hit. The path is chosen per window of WINDOW steps on the absolute step grid (and
kept across calls), so how a caller splits its `advance_to` calls never changes a single bit.
"""

from __future__ import annotations

import math

import pymunk

from world.arena import Arena, clearance
from world.drive import DriveModel
from world.space import StepClock

CLEARANCE_MARGIN_MM = 2.0  # beyond pymunk's collision slop
WINDOW = 16  # steps per path decision
REST, FREE, CONTACT = "rest", "free", "contact"
REST_SPEED = 1e-6  # mm/s, below which a body without drive counts as still
REST_RATE = 1e-9  # rad/s


def bounding_radius(body: pymunk.Body) -> float:
    """Largest distance of any vertex (or circle edge) of the body's shapes from its centre."""
    r = 0.0
    for shape in body.shapes:
        if isinstance(shape, pymunk.Poly):
            r = max(r, max(math.hypot(v.x, v.y) for v in shape.get_vertices()))
        elif isinstance(shape, pymunk.Circle):
            r = max(r, math.hypot(*shape.offset) + shape.radius)
    return r


class BodyIntegrator:
    """The body's state as floats, stepped in lockstep with the clock."""

    def __init__(self, space: pymunk.Space, body: pymunk.Body, arena: Arena, drive: DriveModel,
                 clock: StepClock) -> None:
        self.space, self.body, self.arena, self.drive, self.clock = space, body, arena, drive, clock
        self.x, self.y = body.position
        self.angle = body.angle
        self.vx = self.vy = self.w = 0.0
        self.accel = (0.0, 0.0)  # world frame, mm/s^2, over the last step
        self.distance = 0.0
        self._radius = bounding_radius(body)
        self._dt = clock.dt_s
        self._synced = True  # the pymunk body holds the current state
        self._mode = ""  # path of the current window ("" = decide now)
        self._budget = 0.0  # free distance left in a FREE window

    def teleport(self, x: float, y: float, angle: float) -> None:
        """Place the body at rest at a pose."""
        self.x, self.y, self.angle = x, y, angle
        self.vx = self.vy = self.w = 0.0
        self.accel = (0.0, 0.0)
        self._mode = ""
        self._push()
        self.space.reindex_shapes_for_body(self.body)

    def run(self, n: int) -> None:
        """Perform `n` steps."""
        step_ns = self.clock.step_ns
        while n > 0:
            index = self.clock.t_ns // step_ns
            if index % WINDOW == 0 or not self._mode or (self._mode == REST
                                                        and not self._resting()):
                self._decide()
            left = min(n, WINDOW - index % WINDOW)  # steps to the end of this window
            if self._mode == REST:
                # nothing moves and nothing can change before the caller returns: skip it all
                self.clock.tick(n)
                self.accel = (0.0, 0.0)
                return
            done = self._free_steps(left) if self._mode == FREE else 0
            if done < left:
                self._mode = CONTACT
                self._contact_steps(left - done)
            n -= left

    def _resting(self) -> bool:
        """No drive and (practically) no motion."""
        return self.drive.at_rest and abs(self.vx) < REST_SPEED and abs(self.vy) < REST_SPEED \
            and abs(self.w) < REST_RATE

    def _decide(self) -> None:
        """Choose the path for the rest of the window from the current state."""
        if self._resting():
            self.vx = self.vy = self.w = 0.0  # residue of the contact solver
            self._synced = False
            self._mode = REST
            return
        self._budget = clearance(self.arena, self.x, self.y) - self._radius - CLEARANCE_MARGIN_MM
        self._mode = FREE if self._budget > 0 else CONTACT

    def _free_steps(self, n: int) -> int:
        """Up to `n` kinematic steps while the distance moved stays within the budget."""
        drive_step, clock, dt = self.drive.step, self.clock, self._dt
        x, y, a, vx, vy, w = self.x, self.y, self.angle, self.vx, self.vy, self.w
        budget, distance = self._budget, self.distance
        cos, sin, hypot = math.cos, math.sin, math.hypot
        t_ns, step_ns = clock.t_ns, clock.step_ns  # the clock ticks once, for all steps done
        pvx = pvy = 0.0  # velocity before the last step (for its acceleration)
        done = 0
        while done < n:
            dx, dy = vx * dt, vy * dt
            step = hypot(dx, dy)
            if step > budget:
                break
            fwd, left, wz = drive_step(t_ns)
            c, s = cos(a), sin(a)
            x, y, a = x + dx, y + dy, a + w * dt
            pvx, pvy = vx, vy
            vx, vy, w = c * fwd - s * left, s * fwd + c * left, wz
            budget -= step
            distance += step
            t_ns += step_ns
            done += 1
        if done:
            clock.tick(done)
            self.x, self.y, self.angle, self.vx, self.vy, self.w = x, y, a, vx, vy, w
            self._budget, self.distance = budget, distance
            self.accel = ((vx - pvx) / dt, (vy - pvy) / dt)
            self._synced = False
        return done

    def _contact_steps(self, n: int) -> None:
        """`n` pymunk steps: the drive's velocity is reached through a force, contacts solved."""
        if not self._synced:
            self._push()
        body, drive, clock, dt = self.body, self.drive, self.clock, self._dt
        k_lin, k_rot = body.mass / dt, body.moment / dt
        for _ in range(n):
            fwd, left, wz = drive.step(clock.t_ns)
            c, s = math.cos(self.angle), math.sin(self.angle)
            body.force = (k_lin * (c * fwd - s * left - self.vx),
                          k_lin * (s * fwd + c * left - self.vy))
            body.torque = k_rot * (wz - self.w)
            self.space.step(dt)
            vx, vy = body.velocity
            x, y = body.position
            self.accel = ((vx - self.vx) / dt, (vy - self.vy) / dt)
            self.distance += math.hypot(x - self.x, y - self.y)
            self.x, self.y, self.angle = x, y, body.angle
            self.vx, self.vy, self.w = vx, vy, body.angular_velocity
            clock.tick()

    def _push(self) -> None:
        """Write the float state into the pymunk body."""
        b = self.body
        b.position = (self.x, self.y)
        b.angle = self.angle
        b.velocity = (self.vx, self.vy)
        b.angular_velocity = self.w
        self._synced = True
