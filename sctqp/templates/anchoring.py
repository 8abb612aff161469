"""Object-relative skills: a skill learned in an object's frame, anchored at the object's (perceived) pose
(:func:`anchor_skill`): its reference distribution moved rigidly (means R mu + t, covariances R Sigma R^T,
:func:`transform_reference`) and the KMP rebuilt on it, the same skill as one learned from the moved
demonstrations."""

from __future__ import annotations

from typing import Literal

import numpy as np

from sctqp.demos.frames import WORLD_FRAME
from sctqp.errors import InvalidParameterError
from sctqp.learning import KMP, ReferenceDistribution
from sctqp.skills import Skill
from sctqp.templates.guards import checked_name

__all__ = ["anchor_skill", "transform_reference"]


def _rigid_transform(rotation: object, translation: object) -> tuple[np.ndarray, np.ndarray]:
    try:
        r = np.asarray(rotation, dtype=np.float64)
        t = np.asarray(translation, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"rotation must be a (3, 3) array and translation a (3,) array, got {rotation!r}, {translation!r}"
        ) from None
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise InvalidParameterError(f"rotation must be a finite (3, 3) array, got shape {r.shape}")
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-9 or np.linalg.det(r) <= 0.0:
        raise InvalidParameterError("rotation must be a proper rotation matrix (R^T R = I, det R = +1)")
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise InvalidParameterError(f"translation must be a finite (3,) array in m, got {translation!r}")
    return r, t


def transform_reference(
    reference: ReferenceDistribution, rotation: np.ndarray, translation: np.ndarray
) -> ReferenceDistribution:
    """The reference moved by the rigid transform x -> R x + t: means R mu + t, covariances R Sigma R^T.

    Args:
        reference: a 3-D reference distribution; rotation: (3, 3) proper rotation; translation: (3,) m.

    Raises:
        InvalidParameterError: not a 3-D ReferenceDistribution, not a rotation, a non-finite translation.
    """
    if not isinstance(reference, ReferenceDistribution) or reference.dim != 3:
        raise InvalidParameterError(f"reference must be a 3-D ReferenceDistribution, got {reference!r:.80}")
    r, t = _rigid_transform(rotation, translation)
    covariances = np.einsum("ij,njk,lk->nil", r, reference.covariances, r)
    covariances = 0.5 * (covariances + np.swapaxes(covariances, 1, 2))
    return ReferenceDistribution(reference.phases.copy(), reference.means @ r.T + t, covariances)


def anchor_skill(
    skill: Skill,
    rotation: np.ndarray,
    translation: np.ndarray,
    *,
    name: str | None = None,
    covariance_scale: float | Literal["calibrated"] = "calibrated",
) -> Skill:
    """A skill learned in an object's frame, anchored at the object's pose (R, t) in the world: the skill
    returned is in the "world" frame (:attr:`Skill.frame`), whatever the frame ``skill`` says.

    The KMP's reference distribution is moved by :func:`transform_reference` and a KMP with the same
    hyperparameters is built on it (``covariance_scale``: "calibrated", as :meth:`Skill.learn` does, is
    invariant under rigid transforms; or a fixed scale); the cylinder has the same number of sections and
    confidence; its orientation, if any, is left-multiplied by R. Corrections of ``skill`` are not carried
    over. Cost: one KMP factorisation and one cylinder build (a few ms for 100 phases).

    Raises:
        InvalidParameterError: not a Skill, a bad rotation or translation.
    """
    if not isinstance(skill, Skill):
        raise InvalidParameterError(f"skill must be a Skill, got {skill!r}")
    kmp, model = skill.kmp, skill.orientation_model
    reference = transform_reference(kmp.original_reference, rotation, translation)
    anchored = KMP(
        reference,
        length_scale=kmp.length_scale,
        covariance_length_scale=kmp.covariance_length_scale,
        regularization=kmp.regularization,
        covariance_regularization=kmp.covariance_regularization,
        covariance_scale=covariance_scale,
        correction_speed=kmp.correction_speed,
    )
    return Skill(
        anchored,
        n_sections=skill.n_sections,
        confidence=skill.confidence,
        name=skill.name if name is None else checked_name("name", name),
        orientation=None if model is None else model.transformed(rotation),
        frame=WORLD_FRAME,
    )
