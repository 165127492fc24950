"""Bit-for-bit determinism for a seed; the seed changes the friction draw."""

from __future__ import annotations

import dataclasses

import numpy as np

from world import World, default_scenario
from world.playback import duty_schedule, play

Trajectory = list[tuple[float, ...]]


def _run(seed: int | None = None, sample_ns: int = 10_000_000, sense: bool = False) -> Trajectory:
    """Play the default scenario and record pose, velocity and IMU truth every sample."""
    sc = default_scenario()
    if seed is not None:
        sc = dataclasses.replace(sc, seed=seed)
    w = World(sc)
    out: Trajectory = []

    def sample(world: World) -> None:
        p, v = world.pose(), world.velocity()
        gyro, accel = world.imu_truth()
        out.append((world.now_ns, p.x_mm, p.y_mm, p.yaw_rad, v.vx_mm_s, v.vy_mm_s, *gyro,
                    *accel, world.distance_travelled))
        if sense:
            world.tof_truth()
            world.camera_frame()

    play(w, sample_ns=sample_ns, on_sample=sample)
    return out


def test_two_runs_are_identical() -> None:
    a, b = _run(), _run()
    assert a == b  # exact float equality, every sample
    moved = np.array(a)[:, -1]
    assert moved[-1] > 300  # the default pattern really drives around


def test_a_different_seed_changes_the_friction_draw_and_the_path() -> None:
    w1, w2 = World(default_scenario()), World(dataclasses.replace(default_scenario(), seed=2))
    assert w1.drive.gains != w2.drive.gains
    assert not np.array_equal(w1.drive.coupling, w2.drive.coupling)
    assert _run(seed=2)[-1] != _run()[-1]


def test_sampling_the_sensors_does_not_change_the_trajectory() -> None:
    assert _run(sample_ns=40_000_000, sense=True) == _run(sample_ns=40_000_000, sense=False)


def test_advance_granularity_does_not_change_the_result() -> None:
    """Advancing in 1 ms, 7 ms or single jumps between commands gives the same end state."""
    sc = default_scenario()
    events = duty_schedule(sc)

    def run(chunk_ns: int | None) -> tuple[float, ...]:
        w = World(sc)
        t = 0
        for when, duties in [*events, (sc.duration_ns, None)]:
            while chunk_ns and t + chunk_ns < when:
                t += chunk_ns
                w.advance_to(t)
            t = when
            w.advance_to(when)
            if duties is not None:
                w.set_motor_duties(duties)
        p = w.pose()
        return (w.now_ns, p.x_mm, p.y_mm, p.yaw_rad, w.distance_travelled)

    assert run(None) == run(1_000_000) == run(7_000_000)


def test_sensor_noise_is_seeded() -> None:
    def frames(seed: int) -> tuple[np.ndarray, np.ndarray]:
        sc = default_scenario()
        sc = dataclasses.replace(sc, seed=seed,
                                 camera=dataclasses.replace(sc.camera, brightness_noise=4.0))
        w = World(sc)
        w.advance_to(50_000_000)
        return w.tof_truth()[0].copy(), w.camera_frame().copy()

    (t1, c1), (t2, c2), (t3, c3) = frames(1), frames(1), frames(9)
    assert np.array_equal(t1, t2) and np.array_equal(c1, c2)
    assert not np.array_equal(t1, t3) and not np.array_equal(c1, c3)


def test_granularity_independence_through_wall_contacts_and_rests() -> None:
    """Free, contact and rest windows are chosen on the step grid, not per call."""
    from world.drive import mix

    schedule = [(0, (0.8, 0.5, 0.4)), (700, (-0.6, 0.7, -0.9)), (1300, (0.0, 0.0, 0.0)),
                (2100, (0.9, -0.9, 0.2)), (2900, (0.0, 0.0, 0.0))]

    def run(chunk_ms: int) -> tuple[float, ...]:
        w = World(default_scenario())
        for i, (start, cmd) in enumerate(schedule):
            end = schedule[i + 1][0] if i + 1 < len(schedule) else 4000
            w.advance_to(start * 1_000_000)
            w.set_motor_duties(mix(*cmd))
            for t in range(start, end, chunk_ms):
                w.advance_to(t * 1_000_000 + 123_456)  # off-grid times too
        w.advance_to(4_000_000_000)
        p, v = w.pose(), w.velocity()
        return (p.x_mm, p.y_mm, p.yaw_rad, v.vx_mm_s, v.vy_mm_s, w.distance_travelled)

    results = {chunk: run(chunk) for chunk in (1, 3, 7, 50, 1000)}
    assert len(set(results.values())) == 1, results
