"""The tick's objective and answer kernels (numba), writing into the QP's preallocated buffers.

Cost on x = [v (nv,) rad/s, slack (1,) m/s] (times 1/2):

    w_lin ||J_p v - v_des||^2 + w_rot ||J_w v - w_des||^2 + rho ||v||^2
    + w_post ||v - k_post N (q_home - q)||^2 + w_slack slack^2 + c_slack slack

N = I - J_t^T (J_t J_t^T + eps I)^-1 J_t projects the posture pull onto the null space of the weighted task
rows J_t (J_p, and J_w when the angular task is weighted): with a zero command the optimum then moves no task
coordinate (J_t v = 0), so the end effector stays where it is instead of drifting toward q_home.

rho = damping + singular_damping (1 - w / w0)^2 when the position manipulability w = sqrt(det(J_p J_p^T))
falls below w0, so joint speeds stay bounded near singularities. The slack terms are constant (written once by
the controller); the linear slack cost makes the penalty exact (the slack is zero while the rows can be met).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sctqp.control.settings import ObjectiveSettings

__all__ = ["assemble_objective", "objective_workspace", "read_answer", "twist_view"]

# objective workspace of `assemble_objective` (float64): parameters, then q_home (nv,), the task weights with
# and without the angular task (6,) each, scratch for the null-space projection (nv + 48,), the desired twist
# [v; w] (6,) last
O_POSTURE_GRADIENT, O_POSTURE_WEIGHT, O_DAMPING, O_SINGULAR_DAMPING, O_THRESHOLD = 0, 1, 2, 3, 4
OBJECTIVE_PARAMS_SIZE = 5
# the projection's scratch besides its (nv,) pull: Gram (6, 6), right side (6,), row ids (6,)
SCRATCH_EXTRA = 48
O_Q_HOME = OBJECTIVE_PARAMS_SIZE


def objective_workspace(settings: ObjectiveSettings, q_home: np.ndarray) -> np.ndarray:
    """The workspace (OBJECTIVE_PARAMS_SIZE + 2 nv + 66,) of `assemble_objective` for ``settings`` and
    q_home (nv,) rad; the desired twist is its last 6 entries (written by the input mapping every tick)."""
    nv = q_home.shape[0]
    workspace = np.zeros(OBJECTIVE_PARAMS_SIZE + nv + 12 + SCRATCH_EXTRA + nv + 6)
    workspace[O_POSTURE_GRADIENT] = settings.posture_weight * settings.posture_gain
    workspace[O_POSTURE_WEIGHT] = settings.posture_weight
    workspace[O_DAMPING] = settings.damping
    workspace[O_SINGULAR_DAMPING] = settings.singular_damping
    workspace[O_THRESHOLD] = settings.manipulability_threshold
    workspace[O_Q_HOME : O_Q_HOME + nv] = q_home
    weights = workspace[O_Q_HOME + nv : O_Q_HOME + nv + 12]
    weights[:6] = settings.linear_weight  # with the angular task
    weights[3:6] = settings.angular_weight
    weights[6:9] = settings.linear_weight  # linear only
    return workspace


def twist_view(workspace: np.ndarray) -> np.ndarray:
    """The desired twist [v (3,) m/s; w (3,) rad/s] inside an objective workspace (a view)."""
    return workspace[-6:]


@numba.njit(cache=True)
def assemble_objective(
    jacobian: np.ndarray,
    q: np.ndarray,
    workspace: np.ndarray,
    with_rotation: bool,
    hessian: np.ndarray,
    gradient: np.ndarray,
) -> tuple[float, float]:
    """Write the v-part of the tick's objective into the QP's buffers; return (manipulability, rho).

    jacobian (6, nv) [J_p; J_w]; q (nv,); workspace: see `objective_workspace`; with_rotation: weight the
    angular task (else its weights are 0). Writes H[:nv, :nv] = J^T diag(weights) J + (rho + w_post) I and
    g[:nv] = -(J^T diag(weights) twist + c_post (q_home - q)).
    """
    nv = jacobian.shape[1]
    params = workspace[:OBJECTIVE_PARAMS_SIZE]
    q_home = workspace[O_Q_HOME : O_Q_HOME + nv]
    start = O_Q_HOME + nv if with_rotation else O_Q_HOME + nv + 6
    weights = workspace[start : start + 6]
    twist = workspace[workspace.shape[0] - 6 :]
    scratch = workspace[O_Q_HOME + nv + 12 : workspace.shape[0] - 6]
    for a in range(nv):
        for b in range(a, nv):
            total = 0.0
            for k in range(6):
                total += jacobian[k, a] * weights[k] * jacobian[k, b]
            hessian[a, b] = total
            hessian[b, a] = total
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0  # J_p J_p^T
    for a in range(nv):
        x, y, z = jacobian[0, a], jacobian[1, a], jacobian[2, a]
        m00 += x * x
        m01 += x * y
        m02 += x * z
        m11 += y * y
        m12 += y * z
        m22 += z * z
    det = m00 * (m11 * m22 - m12 * m12) - m01 * (m01 * m22 - m12 * m02) + m02 * (m01 * m12 - m11 * m02)
    manipulability = math.sqrt(det if det > 0.0 else 0.0)
    rho = params[O_DAMPING]
    w0 = params[O_THRESHOLD]
    if manipulability < w0:
        ratio = 1.0 - manipulability / w0
        rho += params[O_SINGULAR_DAMPING] * ratio * ratio
    extra = rho + params[O_POSTURE_WEIGHT]
    posture = params[O_POSTURE_GRADIENT]
    pull = scratch[:nv]
    for a in range(nv):
        pull[a] = q_home[a] - q[a]
    if posture != 0.0:
        _null_space_projection(jacobian, weights, pull, scratch[nv:])
    for a in range(nv):
        hessian[a, a] += extra
        total = 0.0
        for k in range(6):
            total += jacobian[k, a] * weights[k] * twist[k]
        gradient[a] = -(total + posture * pull[a])
    return manipulability, rho


@numba.njit(cache=True)
def _null_space_projection(
    jacobian: np.ndarray, weights: np.ndarray, d: np.ndarray, scratch: np.ndarray
) -> None:
    """d (nv,) <- (I - A^T (A A^T + eps I)^-1 A) d in place, A the rows of jacobian (6, nv) whose weight is
    > 0 (eps = 1e-12 times the trace of A A^T / m keeps a singular A solvable); scratch (>= 48,)."""
    nv = jacobian.shape[1]
    rows = scratch[42:48]  # the jacobian rows of A (as floats)
    m = 0
    for k in range(6):
        if weights[k] > 0.0:
            rows[m] = k
            m += 1
    if m == 0:
        return
    gram = scratch[:36].reshape((6, 6))
    y = scratch[36:42]
    trace = 0.0
    for i in range(m):
        ri = int(rows[i])
        total = 0.0
        for a in range(nv):
            total += jacobian[ri, a] * d[a]
        y[i] = total
        for j in range(i, m):
            rj = int(rows[j])
            total = 0.0
            for a in range(nv):
                total += jacobian[ri, a] * jacobian[rj, a]
            gram[i, j] = total
            gram[j, i] = total
        trace += gram[i, i]
    eps = 1e-12 * trace / m + 1e-300
    for i in range(m):
        gram[i, i] += eps
    # Cholesky solve of gram x = y (symmetric positive definite, m <= 6)
    for j in range(m):
        total = gram[j, j]
        for k in range(j):
            total -= gram[j, k] * gram[j, k]
        if not total > 0.0:
            return  # not positive definite (non-finite Jacobian): leave d as it is
        diagonal = math.sqrt(total)
        gram[j, j] = diagonal
        for i in range(j + 1, m):
            total = gram[i, j]
            for k in range(j):
                total -= gram[i, k] * gram[j, k]
            gram[i, j] = total / diagonal
    for i in range(m):
        total = y[i]
        for k in range(i):
            total -= gram[i, k] * y[k]
        y[i] = total / gram[i, i]
    for i in range(m - 1, -1, -1):
        total = y[i]
        for k in range(i + 1, m):
            total -= gram[k, i] * y[k]
        y[i] = total / gram[i, i]
    for i in range(m):
        ri = int(rows[i])
        for a in range(nv):
            d[a] -= jacobian[ri, a] * y[i]


#: The answer's joint velocities are cut towards zero (never faster) to multiples of 2**-30 rad/s (about
#: 1e-9): proxsuite's builds (portable, AVX-2, AVX-512) answer the same QP 1e-16 apart, which the arm's
#: contacts would amplify; the cut velocity is the same whichever build is loaded
#: (docs/decisions/0106-velocity-quantum.md).
VELOCITY_QUANTUM_INVERSE = float(2**30)


@numba.njit(cache=True)
def read_answer(
    x: np.ndarray, jacobian: np.ndarray, row_excess: np.ndarray, velocity: np.ndarray, predicted: np.ndarray
) -> tuple[float, int]:
    """From the accepted answer x = [v; slack] (nv + 1,): velocity (nv,) = v cut to the quantum, predicted
    (3,) = J_p v;
    returns (slack, number of rows at their bound: C x - u > -1e-6; padded rows sit at about -1e20)."""
    nv = velocity.shape[0]
    for j in range(nv):
        velocity[j] = math.trunc(x[j] * VELOCITY_QUANTUM_INVERSE) / VELOCITY_QUANTUM_INVERSE
    for r in range(3):
        total = 0.0
        for j in range(nv):
            total += jacobian[r, j] * x[j]
        predicted[r] = total
    active = 0
    for e in row_excess:
        if e > -1e-6:
            active += 1
    return x[nv], active
