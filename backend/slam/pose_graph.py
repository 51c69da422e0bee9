"""A 2-D pose graph and its Gauss-Newton optimisation (Grisetti et al., "A tutorial on
graph-based SLAM", 2010; Probabilistic Robotics, ch. 11).

Nodes are robot poses ``(x, y, theta)``; an edge ``i -> j`` is a measurement ``z`` of
pose j seen from pose i (odometry, or a scan matched to a local map) with an
information matrix (inverse covariance). Optimising finds the poses that
explain all edges best in the least-squares sense:

    minimise  sum over edges  e_ij^T  Omega_ij  e_ij,
    e_ij = z_ij^-1 (+) (x_i^-1 (+) x_j)      (the edge's error, as a pose)

Each Gauss-Newton iteration linearises every error around the current poses,
adds the edges' blocks into the normal equations ``H dx = -b`` and solves them.
Loop-closure edges may be wrong, so they can be marked ``robust``: their weight
falls off as ``1 / (1 + chi² / c²)`` (a Cauchy kernel; chi is the error in standard
deviations, c = ``robust_sd``), so a bad match far outside its stated accuracy hardly
pulls at all, and the path bends a little instead of breaking. Pose 0 is held fixed (it is the
run's start pose, which anchors the map frame).

The normal equations are solved densely: a few hundred poses (loop closure
optimises keyframes, see ``loop_closure``) take a fraction of a second.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from backend.slam.pose import wrap_angles


@dataclass
class PoseGraph:
    """Edges between pose indices, each with a measured relative pose and its information."""

    i: list[int] = field(default_factory=list)
    j: list[int] = field(default_factory=list)
    z: list[np.ndarray] = field(default_factory=list)
    information: list[np.ndarray] = field(default_factory=list)
    robust: list[bool] = field(default_factory=list)

    def add(
        self, i: int, j: int, z: np.ndarray, information: np.ndarray, robust: bool = False
    ) -> None:
        """Pose ``j`` measured as ``z`` in the frame of pose ``i``."""
        if i == j:
            raise ValueError("an edge joins two different poses")
        self.i.append(int(i))
        self.j.append(int(j))
        self.z.append(np.asarray(z, dtype=np.float64).reshape(3))
        self.information.append(np.asarray(information, dtype=np.float64).reshape(3, 3))
        self.robust.append(bool(robust))

    def __len__(self) -> int:
        return len(self.i)


def edge_errors(poses: np.ndarray, graph: PoseGraph) -> np.ndarray:
    """``(E, 3)`` errors of every edge at ``poses``: the measurement's residual, in its frame."""
    return _linearise(poses, graph)[0]


def _linearise(poses: np.ndarray, graph: PoseGraph) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors ``(E, 3)`` and their Jacobians ``(E, 3, 3)`` with respect to pose i and pose j."""
    i, j = np.asarray(graph.i), np.asarray(graph.j)
    z = np.asarray(graph.z).reshape(-1, 3)
    xi, xj = poses[i], poses[j]
    ci, si = np.cos(xi[:, 2]), np.sin(xi[:, 2])
    cz, sz = np.cos(z[:, 2]), np.sin(z[:, 2])
    dx, dy = xj[:, 0] - xi[:, 0], xj[:, 1] - xi[:, 1]
    # Pose j in the frame of pose i, then its offset from z, expressed in z's frame.
    local_x, local_y = ci * dx + si * dy, -si * dx + ci * dy
    ex, ey = local_x - z[:, 0], local_y - z[:, 1]
    errors = np.column_stack(
        [cz * ex + sz * ey, -sz * ex + cz * ey, wrap_angles(xj[:, 2] - xi[:, 2] - z[:, 2])]
    )
    # R_z^T R_i^T, and the derivative of R_i^T (dx, dy) by theta_i.
    rot = np.empty((i.size, 2, 2))
    rot[:, 0, 0], rot[:, 0, 1] = cz * ci - sz * si, cz * si + sz * ci
    rot[:, 1, 0], rot[:, 1, 1] = -sz * ci - cz * si, cz * ci - sz * si
    # d(R_i^T d)/d theta_i = (local_y, -local_x), then turned into z's frame.
    d_err = np.column_stack([cz * local_y - sz * local_x, -sz * local_y - cz * local_x])
    jac_i = np.zeros((i.size, 3, 3))
    jac_j = np.zeros((i.size, 3, 3))
    jac_i[:, :2, :2] = -rot
    jac_i[:, :2, 2] = d_err
    jac_i[:, 2, 2] = -1.0
    jac_j[:, :2, :2] = rot
    jac_j[:, 2, 2] = 1.0
    return errors, jac_i, jac_j


def optimise(
    poses: np.ndarray,
    graph: PoseGraph,
    iterations: int = 15,
    robust_sd: float = 3.0,
    tolerance: float = 1e-7,
) -> np.ndarray:
    """Gauss-Newton from ``poses`` (K, 3); returns the optimised poses (pose 0 unchanged)."""
    x = np.array(poses, dtype=np.float64, copy=True)
    k = x.shape[0]
    if k < 2 or len(graph) == 0:
        return x
    i, j = np.asarray(graph.i), np.asarray(graph.j)
    if i.max() >= k or j.max() >= k or min(i.min(), j.min()) < 0:
        raise ValueError("an edge refers to a pose that is not in the graph")
    information = np.asarray(graph.information).reshape(-1, 3, 3)
    robust = np.asarray(graph.robust, dtype=bool)
    blocks = np.arange(3)
    for _ in range(iterations):
        errors, jac_i, jac_j = _linearise(x, graph)
        omega = information.copy()
        if robust.any():
            chi2 = np.einsum("ea,eab,eb->e", errors, information, errors)
            scale = 1.0 / (1.0 + chi2 / robust_sd**2)
            omega[robust] *= scale[robust, None, None]
        h = np.zeros((3 * k, 3 * k))
        b = np.zeros(3 * k)
        for a_idx, a_jac in ((i, jac_i), (j, jac_j)):
            weighted = np.einsum("eba,ebc->eac", a_jac, omega)  # J_a^T Omega
            np.add.at(b, (3 * a_idx[:, None] + blocks), np.einsum("eac,ec->ea", weighted, errors))
            for c_idx, c_jac in ((i, jac_i), (j, jac_j)):
                rows = (3 * a_idx[:, None, None] + blocks[None, :, None]).repeat(3, axis=2)
                cols = (3 * c_idx[:, None, None] + blocks[None, None, :]).repeat(3, axis=1)
                np.add.at(h, (rows, cols), np.einsum("eac,ecd->ead", weighted, c_jac))
        # Pose 0 is the start pose, which anchors the map frame: held, only the others are solved.
        step = np.zeros((k, 3))
        step[1:] = np.linalg.solve(h[3:, 3:], -b[3:]).reshape(k - 1, 3)
        x += step
        x[:, 2] = wrap_angles(x[:, 2])
        if np.abs(step).max() < tolerance:
            break
    return x
