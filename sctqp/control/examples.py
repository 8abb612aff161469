"""Small ready-made scenarios for tests, examples and benchmarks of the controller."""

from __future__ import annotations

from typing import Any

import numpy as np

from sctqp.errors import InvalidParameterError


def analytic_approach_cylinder(
    n_sections: int = 200,
    *,
    start: tuple[float, float, float] = (0.35, 0.1, 0.5),
    goal: tuple[float, float, float] = (0.6, 0.0, 0.3),
    start_std: float = 0.04,
    goal_std: float = 0.008,
    bulge: float = 0.05,
) -> Any:
    """A GeneralizedCylinder in the Panda's workspace, from an analytic curve (no learning involved).

    Directrix: a curve from ``start`` to ``goal`` (m) bowed up by ``bulge`` (m) mid-way; isotropic
    covariance whose standard deviation shrinks from ``start_std`` to ``goal_std`` (m) toward the end.
    """
    from sctqp.cylinder import GeneralizedCylinder

    if n_sections < 2:
        raise InvalidParameterError(f"n_sections must be >= 2, got {n_sections}")
    phases = np.linspace(0.0, 1.0, n_sections)
    a = np.asarray(start, dtype=np.float64)
    b = np.asarray(goal, dtype=np.float64)
    means = a[None, :] + phases[:, None] * (b - a)[None, :]
    means[:, 2] += bulge * np.sin(np.pi * phases)
    std = start_std + (goal_std - start_std) * phases**1.5
    covariances = (std**2)[:, None, None] * np.eye(3)[None, :, :]
    return GeneralizedCylinder.from_trajectory(phases, means, covariances)


def solve_position_ik(
    robot: Any,
    target: np.ndarray,
    q_start: np.ndarray,
    *,
    iterations: int = 200,
    damping: float = 1e-3,
    tolerance: float = 1e-6,
) -> np.ndarray:
    """Damped least-squares IK on the end-effector position (3,) m from q_start (nv,); returns q (nv,).

    Keeps q inside [q_min, q_max] (clipped each iteration). Raises InvalidParameterError if the target is not
    reached within ``tolerance`` (m).
    """
    q = np.array(q_start, dtype=np.float64)
    target = np.asarray(target, dtype=np.float64)
    for _ in range(iterations):
        p, _, jacobian = robot.kinematics(q)
        error = target - p
        if np.linalg.norm(error) < tolerance:
            return q
        jp = jacobian[:3]
        step = jp.T @ np.linalg.solve(jp @ jp.T + damping * np.eye(3), error)
        q = np.clip(q + step, robot.q_min, robot.q_max)
    p, _, _ = robot.kinematics(q)
    if np.linalg.norm(target - p) >= tolerance:
        raise InvalidParameterError(
            f"IK did not reach {target} (residual {np.linalg.norm(target - p):.2e} m)"
        )
    return q
