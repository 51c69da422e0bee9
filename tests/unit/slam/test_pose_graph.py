"""Pose graph: analytic Jacobians against finite differences, exact recovery of a consistent
graph, a loop closure spread over the loop, and a robust edge that limits a wrong match."""

from __future__ import annotations

import numpy as np
import pytest

from backend.slam.pose_graph import PoseGraph, _linearise, edge_errors, optimise


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    c, s = np.cos(a[2]), np.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return np.array([c * dx + s * dy, -s * dx + c * dy, np.angle(np.exp(1j * (b[2] - a[2])))])


def square_loop(steps_per_side: int = 5, side_m: float = 1.0) -> np.ndarray:
    """Poses around a square, turning left at each corner, back to the start."""
    poses = [np.zeros(3)]
    for side in range(4):
        heading = side * np.pi / 2
        for _ in range(steps_per_side):
            x, y, _ = poses[-1]
            step = side_m / steps_per_side
            poses.append(
                np.array([x + step * np.cos(heading), y + step * np.sin(heading), heading])
            )
        poses[-1][2] = heading + np.pi / 2
    poses[-1][2] = np.angle(np.exp(1j * poses[-1][2]))
    return np.array(poses)


def chain_graph(truth: np.ndarray, information: np.ndarray) -> PoseGraph:
    graph = PoseGraph()
    for k in range(len(truth) - 1):
        graph.add(k, k + 1, relative(truth[k], truth[k + 1]), information)
    return graph


def test_jacobians_match_finite_differences() -> None:
    rng = np.random.default_rng(3)
    poses = rng.normal(size=(2, 3))
    graph = PoseGraph()
    graph.add(0, 1, np.array([0.3, -0.2, 0.4]), np.eye(3))
    _, jac_i, jac_j = _linearise(poses, graph)
    eps = 1e-6
    for node, jac in ((0, jac_i[0]), (1, jac_j[0])):
        numeric = np.zeros((3, 3))
        for axis in range(3):
            plus, minus = poses.copy(), poses.copy()
            plus[node, axis] += eps
            minus[node, axis] -= eps
            numeric[:, axis] = (edge_errors(plus, graph)[0] - edge_errors(minus, graph)[0]) / (
                2 * eps
            )
        np.testing.assert_allclose(jac, numeric, atol=1e-6)


def test_a_consistent_graph_is_solved_exactly_from_a_distorted_start() -> None:
    truth = square_loop()
    graph = chain_graph(truth, np.eye(3) * 100.0)
    start = truth + np.random.default_rng(0).normal(scale=[0.05, 0.05, 0.05], size=truth.shape)
    start[0] = truth[0]
    solved = optimise(start, graph)
    np.testing.assert_allclose(solved[:, :2], truth[:, :2], atol=1e-6)
    assert np.allclose(np.angle(np.exp(1j * (solved[:, 2] - truth[:, 2]))), 0.0, atol=1e-6)
    np.testing.assert_array_equal(solved[0], start[0])  # the origin stays put


def test_a_loop_closure_spreads_the_drift_over_the_loop() -> None:
    truth = square_loop()
    drifted_odometry = []
    for k in range(len(truth) - 1):
        z = relative(truth[k], truth[k + 1])
        z[2] += np.radians(1.0)  # every step turns one degree too far
        drifted_odometry.append(z)
    graph = PoseGraph()
    for k, z in enumerate(drifted_odometry):
        graph.add(k, k + 1, z, np.diag([1e4, 1e4, 1e3]))
    dead_reckoning = [np.zeros(3)]
    for z in drifted_odometry:
        a = dead_reckoning[-1]
        c, s = np.cos(a[2]), np.sin(a[2])
        dead_reckoning.append(
            np.array([a[0] + c * z[0] - s * z[1], a[1] + s * z[0] + c * z[1], a[2] + z[2]])
        )
    dead_reckoning = np.array(dead_reckoning)
    end_error_before = np.hypot(*(dead_reckoning[-1, :2] - truth[-1, :2]))
    # The last pose is the first one again: a loop closure with the truth's relative pose.
    graph.add(0, len(truth) - 1, relative(truth[0], truth[-1]), np.eye(3) * 1e5)
    solved = optimise(dead_reckoning, graph)
    before = np.sqrt(np.mean(np.sum((dead_reckoning[:, :2] - truth[:, :2]) ** 2, axis=1)))
    after = np.sqrt(np.mean(np.sum((solved[:, :2] - truth[:, :2]) ** 2, axis=1)))
    assert end_error_before > 0.1
    assert np.hypot(*(solved[-1, :2] - truth[-1, :2])) < 0.01
    assert after < before / 3


@pytest.mark.parametrize("robust", [False, True])
def test_a_robust_edge_limits_a_wrong_loop_closure(robust: bool) -> None:
    truth = square_loop()
    graph = chain_graph(truth, np.diag([1e4, 1e4, 1e4]))
    wrong = relative(truth[0], truth[-1]) + np.array([0.5, 0.0, 0.0])  # half a metre off
    graph.add(0, len(truth) - 1, wrong, np.eye(3) * 1e4, robust=robust)
    solved = optimise(truth.copy(), graph)
    moved = np.hypot(*(solved[-1, :2] - truth[-1, :2]))
    if robust:
        assert moved < 0.1
    else:
        assert moved > 0.2


def test_edges_must_join_poses_of_the_graph() -> None:
    graph = PoseGraph()
    with pytest.raises(ValueError, match="two different poses"):
        graph.add(1, 1, np.zeros(3), np.eye(3))
    graph.add(0, 5, np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="not in the graph"):
        optimise(np.zeros((3, 3)), graph)
