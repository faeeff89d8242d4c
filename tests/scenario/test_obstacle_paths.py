"""The balls' scripted paths (drake_pbds.scenario.obstacle_paths): a
``!Linear`` with a ``turnaround`` reverses at bounded acceleration, exactly
on its trapezoidal speed profile; without one it reverses in no time, as
before; bad turnarounds are one-line errors."""

import re
from pathlib import Path

import numpy as np
import pytest

from drake_pbds.scenario import tree_schema as ts
from drake_pbds.scenario.config import ConfigError, load_scenario
from drake_pbds.scenario.diagram import build
from drake_pbds.scenario.obstacle_paths import check_path, path_trajectory

ROOT = Path(__file__).resolve().parents[2]
C0, C1 = np.array([0.4, -0.2, 0.5]), np.array([0.1, 0.3, 0.7])
L = float(np.linalg.norm(C1 - C0))


def _line(speed=0.4, turnaround=0.5, start_time=0.7, duration=6.0):
    ball = ts.MovingBall(center=C0.tolist(), radius=0.05,
                         path=ts.Linear(to=C1.tolist(), speed=speed, start_time=start_time,
                                        turnaround=turnaround))
    assert check_path(ball) is None
    return path_trajectory(ball, duration)


def _samples(traj, t):
    p = np.array([traj.value(x).ravel() for x in t])
    v = np.array([traj.EvalDerivative(x, 1).ravel() for x in t])
    a = np.array([traj.EvalDerivative(x, 2).ravel() for x in t])
    return p, v, a


def test_a_turnaround_reverses_on_the_segment_at_bounded_acceleration():
    s, T, t0 = 0.4, 0.5, 0.7
    traj = _line(s, T, t0)
    t = np.linspace(0.0, 6.0, 6001)
    p, v, a = _samples(traj, t)
    u = (p - C0) @ (C1 - C0) / L
    assert np.allclose(p, C0 + np.outer(u / L, C1 - C0), atol=1e-12)  # on the line
    assert u.min() > -1e-12 and u.max() < L + 1e-12
    assert u.max() > L - 1e-6  # reaches the far end (the grid misses the instant)
    assert np.abs(np.linalg.norm(v, axis=1)).max() == pytest.approx(s)
    assert np.linalg.norm(a, axis=1).max() <= 2 * s / T * (1 + 1e-9)
    # at rest before the start, then continuous: no velocity jump anywhere
    assert np.all(v[t < t0] == 0)
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert dv.max() <= 2 * s / T * 1e-3 * (1 + 1e-6)
    # a leg from rest to rest lasts L / s + T / 2: back at c0, at rest, two legs on
    leg = L / s + T / 2
    assert np.allclose(traj.value(t0 + 2 * leg).ravel(), C0, atol=1e-12)
    assert np.allclose(traj.EvalDerivative(t0 + leg, 1).ravel(), 0, atol=1e-12)
    assert np.allclose(traj.value(t0 + leg).ravel(), C1, atol=1e-12)


def test_the_velocity_is_the_positions_rate():
    traj, h = _line(), 1e-6
    for x in np.linspace(0.8, 5.9, 37):
        fd = (traj.value(x + h) - traj.value(x - h)).ravel() / (2 * h)
        assert np.allclose(traj.EvalDerivative(x, 1).ravel(), fd, atol=1e-6)


def test_without_a_turnaround_the_line_reverses_in_no_time():
    s = 0.4
    traj = _line(s, turnaround=0.0)
    leg = L / s
    before, after = (traj.EvalDerivative(0.7 + leg + dt, 1).ravel() for dt in (-1e-6, 1e-6))
    assert np.allclose(before, -after) and np.linalg.norm(before) == pytest.approx(s)


@pytest.mark.parametrize("turnaround, message", [
    (-0.1, r"turnaround: must be non-negative \(s\), got -0\.1"),
    (float("nan"), r"turnaround: must be non-negative \(s\), got nan"),
    (10.0, r"turnaround: 10 s brakes over more than the segment: it must be less than"),
])
def test_bad_turnarounds_are_named(turnaround, message):
    ball = ts.MovingBall(center=C0.tolist(), radius=0.05,
                         path=ts.Linear(to=C1.tolist(), speed=0.4, turnaround=turnaround))
    assert re.match(message, check_path(ball))


def test_a_bad_turnaround_in_a_file_is_one_line(tmp_path):
    scene = ROOT / "diagrams/iiwa_moving_obstacles.yaml"
    text = scene.read_text()
    assert "speed: 0.3}" in text
    f = tmp_path / "bad.yaml"
    f.write_text(text.replace("speed: 0.3}", "speed: 0.3, turnaround: -1.0}", 1))
    with pytest.raises(ConfigError, match=r"tree\.tasks\[1\]\.balls\[0\]\.path\.turnaround: "
                                          r"!Linear: must be non-negative") as err:
        build(load_scenario(f), file=str(f))
    assert str(err.value).startswith(str(f)) and "\n" not in str(err.value)
