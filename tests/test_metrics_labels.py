"""The metrics' label sets stay bounded whatever robot ids arrive (fuzzed key chunks, a
misbehaving fleet): at most ``max_robots`` robot values, the rest under ``robot="_other"``."""

from __future__ import annotations

import re

import numpy as np

from service.metrics import OTHER_ROBOT, ServiceMetrics

TIMINGS = {"floor_ms": 1.0, "labelling_ms": 2.0, "total_ms": 3.5}


def _feed(metrics: ServiceMetrics, robot: str) -> None:
    metrics.frame_received(robot)
    metrics.frame_dropped(robot)
    metrics.error(robot, "bad_frame")
    metrics.result_published(robot, TIMINGS)
    metrics.inflight(robot, +1)
    metrics.inflight(robot, -1)


def _series(text: str) -> list[str]:
    return [line for line in text.splitlines() if line and not line.startswith("#")]


def test_fuzzed_robot_ids_do_not_grow_the_label_sets() -> None:
    metrics = ServiceMetrics(max_robots=4)
    for robot in ("alpha", "beta", "gamma", "delta"):
        _feed(metrics, robot)
    rng = np.random.default_rng(15)
    sizes = []
    for _ in range(3):
        for _ in range(500):
            _feed(metrics, "".join(map(chr, rng.integers(33, 0x2FF, int(rng.integers(1, 40))))))
        sizes.append(len(_series(metrics.render().decode())))
    assert sizes[0] == sizes[1] == sizes[2], sizes  # no new series after the first strangers
    robots = set(re.findall(r'robot="([^"]*)"', metrics.render().decode()))
    assert robots == {"alpha", "beta", "gamma", "delta", OTHER_ROBOT}
    _feed(metrics, "alpha")  # the robots seen first keep their own series
    assert 'fcm_people_frames_received_total{robot="alpha"} 2.0' in metrics.render().decode()
    assert f'fcm_people_frames_received_total{{robot="{OTHER_ROBOT}"}} 1500.0' in metrics.render().decode()
