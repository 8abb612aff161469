"""Via-points: replace the nearest reference point or append one, and update the KMP's factored systems.

The points are kept in the factors' order (appended points last); the returned :class:`ReferenceDistribution`
is the sorted, validated view. ``"full"`` refactorises (O((ND)^3)); ``"incremental"`` updates the factors in
O((ND)^2) (:class:`~sctqp.learning.system.FactoredSystem`). Arguments are validated by the caller
(:meth:`sctqp.learning.KMP.add_via_point`); nothing is modified here, a new state is returned, with the
covariance's update as a function that the KMP applies when its covariance is first needed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from sctqp.errors import InvalidParameterError
from sctqp.learning.covariance import CovarianceOperator
from sctqp.learning.reference import ReferenceDistribution
from sctqp.learning.system import FactoredSystem


@dataclass(frozen=True)
class PointSet:
    """Phases (N,), means (N, D), covariances (N, D, D) of a KMP in its factors' order (read-only arrays)."""

    phases: np.ndarray
    means: np.ndarray
    covariances: np.ndarray


@dataclass(frozen=True)
class ViaPointUpdate:
    """The KMP state after a via-point: points, sorted reference, the new point's index in the reference,
    the factored mean system, and ``covariance``: the update of the covariance operator (same scale as
    before), a function of the operator before the via-point, applied when the covariance is needed."""

    points: PointSet
    reference: ReferenceDistribution
    index: int
    mean_system: FactoredSystem
    covariance: Callable[[CovarianceOperator], CovarianceOperator]


def insert_via_point(
    points: PointSet,
    mean_system: FactoredSystem,
    *,
    shared: bool,
    phase: float,
    mean: np.ndarray,
    cov: np.ndarray,
    tolerance: float,
    method: str,
    max_size: int,
) -> ViaPointUpdate:
    """Replace the point nearest to ``phase`` if it lies within ``tolerance`` (it moves to ``phase``: the
    point is removed and {phase, mean, cov} appended, so the mean meets the via-point where it is asked), else
    append {phase, mean (D,), cov (D, D)} (at most ``max_size`` = N D in all). ``shared``: the covariance
    uses the mean's system (same l and lambda)."""
    d = mean.shape[0]
    n = points.phases.shape[0]
    distance = np.abs(points.phases - phase)
    nearest = int(np.argmin(distance))
    replace = bool(distance[nearest] <= tolerance)
    if replace:
        phases = np.append(np.delete(points.phases, nearest), phase)
        means = np.concatenate([np.delete(points.means, nearest, axis=0), mean[None]], axis=0)
        covs = np.concatenate([np.delete(points.covariances, nearest, axis=0), cov[None]], axis=0)
        index = n - 1
    else:
        if (n + 1) * d > max_size:
            raise InvalidParameterError(
                f"appending a via-point would exceed MAX_SYSTEM_SIZE = {max_size} (N D); replace an existing "
                "point (pass a tolerance) instead"
            )
        phases = np.append(points.phases, phase)
        means = np.concatenate([points.means, mean[None]], axis=0)
        covs = np.concatenate([points.covariances, cov[None]], axis=0)
        index = n
    order = np.argsort(phases, kind="stable")
    reference = ReferenceDistribution(phases[order], means[order], covs[order])  # validates (SPD, distinct)
    inverse = np.empty_like(order)
    inverse[order] = np.arange(order.size)
    new_points = PointSet(
        *(np.array(a[inverse]) for a in (reference.phases, reference.means, reference.covariances))
    )
    for a in (new_points.phases, new_points.means, new_points.covariances):
        a.flags.writeable = False
    move = _Move(replace, nearest, np.delete(points.phases, nearest) if replace else points.phases, phase)
    if method == "full":
        new_mean = FactoredSystem.build(
            new_points.phases,
            new_points.covariances,
            length_scale=mean_system.length_scale,
            regularization=mean_system.regularization,
        )
    else:
        new_mean = move.applied(mean_system, cov)
    return ViaPointUpdate(
        points=new_points,
        reference=reference,
        index=int(inverse[index]),
        mean_system=new_mean,
        covariance=partial(
            _updated_covariance,
            points=new_points,
            mean_system=new_mean if shared else None,
            full=method == "full",
            move=move,
            cov=cov,
        ),
    )


@dataclass(frozen=True)
class _Move:
    """An incremental via-point: point ``nearest`` removed if ``replace``, then one appended at ``phase``
    after the ``remaining`` phases (N or N - 1,)."""

    replace: bool
    nearest: int
    remaining: np.ndarray
    phase: float

    def applied(self, system: FactoredSystem, sigma: np.ndarray) -> FactoredSystem:
        """``system`` with the replaced point's rows removed (rank-1 updates of the trailing factor) and a
        border of D columns for the point at ``phase`` with covariance ``sigma`` (D, D)."""
        base = system.without_point(self.nearest) if self.replace else system
        return base.with_point_appended(self.remaining, self.phase, sigma)


def _updated_covariance(
    covariance: CovarianceOperator,
    *,
    points: PointSet,
    mean_system: FactoredSystem | None,
    full: bool,
    move: _Move,
    cov: np.ndarray,
) -> CovarianceOperator:
    """The covariance operator on the new ``points``: its system (the new mean system when shared, else
    refactorised or incrementally updated) and the leverage system, same c and sigma0."""
    cov_system = covariance.system
    leverage = covariance.leverage
    variance = np.array([[covariance.leverage_variance()]])
    if full:
        new_cov = mean_system
        if new_cov is None:
            new_cov = FactoredSystem.build(
                points.phases,
                points.covariances,
                length_scale=cov_system.length_scale,
                regularization=cov_system.regularization,
                dimension_major=True,
            )
        if leverage is not None:
            leverage = FactoredSystem.build(
                points.phases,
                np.full((points.phases.shape[0], 1, 1), variance[0, 0]),
                length_scale=cov_system.length_scale,
                regularization=cov_system.regularization,
            )
    else:
        new_cov = move.applied(cov_system, cov) if mean_system is None else mean_system
        if leverage is not None:
            leverage = move.applied(leverage, variance)
    return covariance.updated(points.phases, points.covariances, new_cov, leverage)
