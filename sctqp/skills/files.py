"""Skill files: a versioned, pickle-free NPZ archive of a :class:`~sctqp.skills.Skill`.

Format ``sctqp-skill`` version 3 (members are plain numeric or string ``.npy`` arrays, read with
``allow_pickle=False`` semantics by :func:`sctqp.demos.fileio.read_npz_arrays`):

- ``format`` (1,) str "sctqp-skill"; ``format_version`` (1,) int64 = 3; ``name`` (1,) str;
  ``frame`` (1,) str, the frame the positions are in ("world" or an object's name, e.g. "bottle":
  :attr:`Skill.frame`); ``n_sections`` (1,) int64; ``confidence`` (1,) float64;
- ``kmp_hyperparameters`` (6,) float64: length_scale, covariance_length_scale, regularization,
  covariance_regularization, correction_speed, covariance_scale; ``kmp_covariance_calibrated`` (1,) int64
  (1: the scale was calibrated at construction, and is recomputed on load);
- the KMP's reference distribution: ``reference_phases`` (N,), ``reference_means`` (N, 3) m,
  ``reference_covariances`` (N, 3, 3) m^2;
- the corrections (C of them): ``correction_phases`` (C,), ``correction_methods`` (C,) str,
  ``correction_amounts`` (C, 3) m, ``correction_widths`` (C,) m, ``correction_centres`` (C,) m,
  ``correction_arc`` (C, G) m and ``correction_grid`` (C, G) (the arc-length bump profiles; zeros for
  "paper_eq2"), ``correction_active`` (1,) int64 (-1: none), ``correction_weight_shift`` (N, 3);
- the orientation model (:class:`~sctqp.learning.orientation.OrientationKMP`), all or none of:
  ``orientation_reference_quaternion`` (4,) (w, x, y, z), ``orientation_tool_axis`` (3,),
  ``orientation_half_angle_limits`` (2,) rad, ``orientation_track_samples`` (1,) int64,
  ``orientation_kmp_hyperparameters`` (6,) and ``orientation_kmp_covariance_calibrated`` (1,) as above, and
  its tangent KMP's reference ``orientation_reference_phases`` (M,), ``orientation_reference_means``
  (M, 3) rad, ``orientation_reference_covariances`` (M, 3, 3) rad^2.

Versions 1 (no orientation members) and 2 (no ``frame``) are read as well, as skills in the frame
:func:`load_skill` is told (default "world"); version 3 is written, so that an older reader refuses a file
with orientation, or in an object's frame, instead of dropping it (and running an object-frame skill as if it
were in the world).

Loading rebuilds the KMP from the reference and hyper-parameters (deterministic), recomputes the correction
columns from the stored profiles and restores the stored weight shift, so the predictions (mean, covariance,
cylinder queries, orientation track) are bit-identical to the saved skill's. Not saved: via-points and
corrections of the orientation KMP (both refused by :func:`save_skill`) and the last correction step
(:meth:`Skill.section_velocity` is zero after a load).
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sctqp.demos.fileio import (
    ArraySpec,
    checked_path,
    describe_path,
    open_for_writing,
    read_npz_arrays,
)
from sctqp.demos.frames import WORLD_FRAME, check_frame
from sctqp.errors import InvalidFileError, InvalidParameterError, SctqpError
from sctqp.skills.skill import Skill

if TYPE_CHECKING:
    from sctqp.learning import KMP
    from sctqp.learning.orientation import OrientationKMP
__all__ = ["SKILL_FORMAT", "SKILL_FORMAT_VERSION", "SKILL_FORMAT_VERSIONS_READ", "load_skill", "save_skill"]

SKILL_FORMAT = "sctqp-skill"
"""The ``format`` field of a skill file."""
SKILL_FORMAT_VERSION = 3
"""The ``format_version`` this code writes (it reads this and the versions in SKILL_FORMAT_VERSIONS_READ)."""
SKILL_FORMAT_VERSIONS_READ = (1, 2, 3)
"""The ``format_version`` values this code reads (1: without orientation; 1 and 2: without a frame)."""

_MAX_POINTS = 4096
_MAX_CORRECTIONS = 10_000
_MAX_GRID = 100_000
_MAX_NAME = 256

_HEADER = {
    "format": ArraySpec("U", (1,), 1, 4 * 64, "a format name"),
    "format_version": ArraySpec("iu", (1,), 1, 8, "an integer version"),
}
_BODY = {
    "name": ArraySpec("U", (1,), 1, 4 * _MAX_NAME, f"a name of at most {_MAX_NAME} characters"),
    "n_sections": ArraySpec("iu", (1,), 1, 8, "an integer"),
    "confidence": ArraySpec("f", (1,), 1, 8, "a float"),
    "kmp_hyperparameters": ArraySpec("f", (6,), 6, 8, "6 floats"),
    "kmp_covariance_calibrated": ArraySpec("iub", (1,), 1, 8, "an integer flag"),
    "reference_phases": ArraySpec("f", (None,), _MAX_POINTS, 8, "reference phases"),
    "reference_means": ArraySpec("f", (None, 3), _MAX_POINTS, 8, "reference means"),
    "reference_covariances": ArraySpec("f", (None, 3, 3), _MAX_POINTS, 8, "reference covariances"),
    "correction_phases": ArraySpec("f", (None,), _MAX_CORRECTIONS, 8, "corrections"),
    "correction_methods": ArraySpec("U", (None,), _MAX_CORRECTIONS, 4 * 16, "correction methods"),
    "correction_amounts": ArraySpec("f", (None, 3), _MAX_CORRECTIONS, 8, "corrections"),
    "correction_widths": ArraySpec("f", (None,), _MAX_CORRECTIONS, 8, "corrections"),
    "correction_centres": ArraySpec("f", (None,), _MAX_CORRECTIONS, 8, "corrections"),
    "correction_arc": ArraySpec("f", (None, None), _MAX_CORRECTIONS, 8 * _MAX_GRID, "corrections"),
    "correction_grid": ArraySpec("f", (None, None), _MAX_CORRECTIONS, 8 * _MAX_GRID, "corrections"),
    "correction_active": ArraySpec("iu", (1,), 1, 8, "an integer"),
    "correction_weight_shift": ArraySpec("f", (None, 3), _MAX_POINTS, 8, "reference points"),
}
_FRAME = {"frame": ArraySpec("U", (1,), 1, 4 * 64, "a frame name")}
_ORIENTATION = {
    "orientation_reference_quaternion": ArraySpec("f", (4,), 4, 8, "a quaternion"),
    "orientation_tool_axis": ArraySpec("f", (3,), 3, 8, "a 3-D axis"),
    "orientation_half_angle_limits": ArraySpec("f", (2,), 2, 8, "2 floats"),
    "orientation_track_samples": ArraySpec("iu", (1,), 1, 8, "an integer"),
    "orientation_kmp_hyperparameters": ArraySpec("f", (6,), 6, 8, "6 floats"),
    "orientation_kmp_covariance_calibrated": ArraySpec("iub", (1,), 1, 8, "an integer flag"),
    "orientation_reference_phases": ArraySpec("f", (None,), _MAX_POINTS, 8, "reference phases"),
    "orientation_reference_means": ArraySpec("f", (None, 3), _MAX_POINTS, 8, "reference means"),
    "orientation_reference_covariances": ArraySpec(
        "f", (None, 3, 3), _MAX_POINTS, 8, "reference covariances"
    ),
}


def save_skill(skill: Skill, path: str | os.PathLike[str]) -> Path:
    """Write ``skill`` (its KMP's reference and hyper-parameters, its corrections) to ``path`` (.npz).

    ``.npz`` is appended when the path has another suffix. Returns the path written.

    Raises:
        InvalidParameterError: not a Skill, a KMP with via-points (not part of the format), a name with NUL.
        InvalidFileError: the path is a directory or cannot be written.
    """
    if not isinstance(skill, Skill):
        raise InvalidParameterError(f"skill must be a Skill, got {type(skill).__name__}")
    target = checked_path(path)
    if target.suffix.lower() != ".npz":
        target = target.with_name(target.name + ".npz")
    kmp = skill.kmp
    reference = kmp.original_reference
    if kmp.n_points != reference.n_points or kmp.reference is not reference:
        raise InvalidParameterError(
            f"skill {skill.name!r}: its KMP has via-points, which skill files do not hold; save the skill "
            "before adding via-points"
        )
    if "\x00" in skill.name or len(skill.name) > _MAX_NAME:
        raise InvalidParameterError(
            f"skill name must have at most {_MAX_NAME} characters and no NUL to be saved, "
            f"got {skill.name!r:.80}"
        )
    c = kmp.corrections_snapshot()
    grids = [p.grid if p is not None else None for p in c.profiles]
    width = max([g.shape[0] for g in grids if g is not None], default=0)
    arc = np.zeros((len(c), width))
    grid = np.zeros((len(c), width))
    widths = np.zeros(len(c))
    centres = np.zeros(len(c))
    for index, profile in enumerate(c.profiles):
        if profile is None:
            continue
        n = profile.grid.shape[0]
        arc[index, :n], grid[index, :n] = profile.arc, profile.grid
        widths[index], centres[index] = profile.width, profile.centre
    model = skill.orientation_model
    if model is not None:
        tangent = model.kmp
        if tangent.reference is not tangent.original_reference or tangent.corrections:
            raise InvalidParameterError(
                f"skill {skill.name!r}: its orientation KMP has via-points or corrections, which skill files "
                "do not hold"
            )
    arrays = {
        "format": np.array([SKILL_FORMAT]),
        "format_version": np.array([SKILL_FORMAT_VERSION], dtype=np.int64),
        "name": np.array([skill.name]),
        "frame": np.array([skill.frame]),
        "n_sections": np.array([skill.n_sections], dtype=np.int64),
        "confidence": np.array([skill.confidence]),
        "kmp_hyperparameters": _hyperparameters(kmp),
        "kmp_covariance_calibrated": np.array([int(_is_calibrated(kmp))], dtype=np.int64),
        "reference_phases": np.asarray(reference.phases),
        "reference_means": np.asarray(reference.means),
        "reference_covariances": np.asarray(reference.covariances),
        "correction_phases": c.phases,
        "correction_methods": np.array(c.methods, dtype="<U16"),
        "correction_amounts": c.amounts.reshape(-1, 3),
        "correction_widths": widths,
        "correction_centres": centres,
        "correction_arc": arc,
        "correction_grid": grid,
        "correction_active": np.array([-1 if c.active is None else c.active], dtype=np.int64),
        "correction_weight_shift": c.weight_shift,
    }
    if model is not None:
        tangent_reference = model.kmp.original_reference
        arrays |= {
            "orientation_reference_quaternion": np.asarray(model.reference_quaternion),
            "orientation_tool_axis": np.asarray(model.tool_axis),
            "orientation_half_angle_limits": np.array([model.min_half_angle, model.max_half_angle]),
            "orientation_track_samples": np.array([model.n_track_samples], dtype=np.int64),
            "orientation_kmp_hyperparameters": _hyperparameters(model.kmp),
            "orientation_kmp_covariance_calibrated": np.array(
                [int(_is_calibrated(model.kmp))], dtype=np.int64
            ),
            "orientation_reference_phases": np.asarray(tangent_reference.phases),
            "orientation_reference_means": np.asarray(tangent_reference.means),
            "orientation_reference_covariances": np.asarray(tangent_reference.covariances),
        }
    with open_for_writing(target, "skill NPZ", binary=True) as handle:
        np.savez(handle, **arrays)  # type: ignore[arg-type]
    return target


def _hyperparameters(kmp: KMP) -> np.ndarray:
    """(6,) the KMP's hyper-parameters in the file's order."""
    return np.array(
        [
            kmp.length_scale,
            kmp.covariance_length_scale,
            kmp.regularization,
            kmp.covariance_regularization,
            kmp.correction_speed,
            kmp.covariance_scale,
        ]
    )


def _is_calibrated(kmp: object) -> bool:
    """True when the KMP's covariance scale was calibrated at construction (recomputed on load)."""
    return bool(getattr(kmp, "covariance_calibrated", False))


def _member_names(path: Path, where: str) -> set[str]:
    try:
        with zipfile.ZipFile(path) as archive:
            return {info.filename.removesuffix(".npy") for info in archive.infolist()}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as error:
        raise InvalidFileError(f"{where}: corrupt or truncated zip archive ({error})") from None


def load_skill(path: str | os.PathLike[str], *, frame: str | None = None) -> Skill:
    """Read a skill written by :func:`save_skill` (never unpickles; every size checked before reading).

    ``frame``: the frame of a version 1 or 2 file, which does not say (None: "world"); a version 3 file's
    skill is in the frame the file says, and a different ``frame`` is refused.

    Raises:
        InvalidFileError: one line naming the file and the problem: missing, a directory, empty, not a zip,
            truncated or corrupt, another format or version, missing or malformed arrays, values a skill
            cannot have.
    """
    target = checked_path(path)
    where = describe_path(target)
    if frame is not None:
        check_frame(frame, "load_skill's frame")
    header = read_npz_arrays_as(target, where, _HEADER, "a format and format_version field")
    name = str(header["format"][0])
    if name != SKILL_FORMAT:
        raise InvalidFileError(f"{where}: format {name!r:.60}, not a {SKILL_FORMAT!r} file")
    version = int(header["format_version"][0])
    if version not in SKILL_FORMAT_VERSIONS_READ:
        raise InvalidFileError(
            f"{where}: {SKILL_FORMAT} format version {version}; "
            f"this sctqp reads versions {', '.join(str(v) for v in SKILL_FORMAT_VERSIONS_READ)}"
        )
    data = read_npz_arrays_as(target, where, _BODY, f"the arrays of a {SKILL_FORMAT} file")
    if version >= 2 and any(name in _ORIENTATION for name in _member_names(target, where)):
        data |= read_npz_arrays_as(target, where, _ORIENTATION, "part of the orientation arrays")
    skill_frame = frame or WORLD_FRAME
    if version >= 3:
        skill_frame = _stored_frame(target, where, frame)
    try:
        return _build(data, where, skill_frame)
    except InvalidFileError:
        raise
    except SctqpError as error:
        raise InvalidFileError(f"{where}: holds values a skill cannot have ({error})") from None


def _stored_frame(target: Path, where: str, expected: str | None) -> str:
    """The frame a version 3 file says (checked; ``expected``, when given, must be it)."""
    stored = str(read_npz_arrays_as(target, where, _FRAME, "the frame field")["frame"][0])
    try:
        check_frame(stored, "its frame")
    except InvalidParameterError as error:
        raise InvalidFileError(f"{where}: {error}") from None
    if expected is not None and stored != expected:
        raise InvalidFileError(f"{where}: a skill in the {stored!r} frame, not in the {expected!r} frame")
    return stored


def read_npz_arrays_as(
    path: Path, where: str, specs: dict[str, ArraySpec], what: str
) -> dict[str, np.ndarray]:
    """:func:`read_npz_arrays`, with a missing member reported as a file that is not of this kind."""
    arrays_present = None
    try:
        return read_npz_arrays(path, specs)
    except InvalidFileError as error:
        if "missing array" not in str(error):
            raise
        arrays_present = _member_names(path, where)
    missing = sorted(set(specs) - arrays_present)
    raise InvalidFileError(f"{where}: not a {SKILL_FORMAT} file, missing {what} ({', '.join(missing)})")


def _kmp(data: dict[str, np.ndarray], prefix: str, where: str) -> KMP:
    """The KMP of the ``{prefix}reference_*`` and ``{prefix}kmp_*`` arrays (deterministic rebuild)."""
    from sctqp.learning import KMP, ReferenceDistribution

    phases = data[f"{prefix}reference_phases"]
    for key in (f"{prefix}reference_means", f"{prefix}reference_covariances"):
        if data[key].shape[0] != phases.shape[0]:
            raise InvalidFileError(
                f"{where}: {key} has {data[key].shape[0]} rows, {prefix}reference_phases {phases.shape[0]}"
            )
    calibrated = bool(data[f"{prefix}kmp_covariance_calibrated"][0])
    length, cov_length, lam, lam_c, speed, scale = _checked_hyperparameters(
        data[f"{prefix}kmp_hyperparameters"], f"{prefix}kmp_hyperparameters", calibrated, where
    )
    reference = ReferenceDistribution(
        phases.copy(), data[f"{prefix}reference_means"].copy(), data[f"{prefix}reference_covariances"].copy()
    )
    kmp = KMP(
        reference,
        length_scale=length,
        covariance_length_scale=cov_length,
        regularization=lam,
        covariance_regularization=lam_c,
        covariance_scale="calibrated" if calibrated else scale,
        correction_speed=speed,
    )
    if calibrated and not abs(kmp.covariance_scale - scale) <= 1e-9 * abs(scale):
        raise InvalidFileError(
            f"{where}: the recomputed {prefix}covariance scale {kmp.covariance_scale:.12g} differs from the "
            f"stored {scale:.12g} (corrupt file)"
        )
    return kmp


def _checked_hyperparameters(
    values: np.ndarray, field: str, calibrated: bool, where: str
) -> tuple[float, float, float, float, float, float]:
    """The (6,) hyper-parameters as floats, each within the KMP's range (a calibrated scale is checked
    against its recomputed value instead); InvalidFileError names the file, the field and the range."""
    from sctqp.learning.kmp_parameters import HYPERPARAMETER_RANGES, checked_hyperparameter

    out = []
    for index, (name, value) in enumerate(zip(HYPERPARAMETER_RANGES, values.tolist(), strict=True)):
        if not (calibrated and name == "covariance_scale"):
            try:
                checked_hyperparameter(name, value)
            except InvalidParameterError as error:
                raise InvalidFileError(f"{where}: {field}[{index}]: {error}") from None
        out.append(float(value))
    return tuple(out)  # type: ignore[return-value]


def _orientation(data: dict[str, np.ndarray], where: str) -> OrientationKMP:
    from sctqp.learning.orientation import OrientationKMP

    low, high = (float(v) for v in data["orientation_half_angle_limits"])
    return OrientationKMP(
        _kmp(data, "orientation_", where),
        data["orientation_reference_quaternion"].copy(),
        tool_axis=data["orientation_tool_axis"].copy(),
        min_half_angle=low,
        max_half_angle=high,
        n_track_samples=int(data["orientation_track_samples"][0]),
    )


def _build(data: dict[str, np.ndarray], where: str, frame: str) -> Skill:
    from sctqp.learning.corrections import CORRECTION_METHODS, BumpProfile

    phases = data["reference_phases"]
    n = phases.shape[0]
    for key in ("reference_means", "reference_covariances", "correction_weight_shift"):
        if data[key].shape[0] != n:
            raise InvalidFileError(f"{where}: {key} has {data[key].shape[0]} rows, reference_phases {n}")
    methods = [str(m) for m in data["correction_methods"]]
    count = len(methods)
    for key in ("correction_phases", "correction_amounts", "correction_widths", "correction_centres"):
        if data[key].shape[0] != count:
            raise InvalidFileError(
                f"{where}: {key} has {data[key].shape[0]} rows, correction_methods {count}"
            )
    for key in ("correction_arc", "correction_grid"):
        if data[key].shape[0] != count:
            raise InvalidFileError(
                f"{where}: {key} has {data[key].shape[0]} rows, correction_methods {count}"
            )
    unknown = sorted(set(methods) - set(CORRECTION_METHODS))
    if unknown:
        raise InvalidFileError(
            f"{where}: unknown correction method(s) {unknown}; allowed {CORRECTION_METHODS}"
        )
    bad = sorted(k for k, a in data.items() if a.dtype.kind == "f" and not np.all(np.isfinite(a)))
    if bad:
        raise InvalidFileError(f"{where}: holds NaN or infinite values (in {', '.join(bad)})")
    active = int(data["correction_active"][0])
    if not -1 <= active < count:
        raise InvalidFileError(
            f"{where}: correction_active {active} is not -1 or one of the {count} corrections"
        )

    kmp = _kmp(data, "", where)
    skill = Skill(
        kmp,
        n_sections=int(data["n_sections"][0]),
        confidence=float(data["confidence"][0]),
        name=str(data["name"][0]),
        orientation=_orientation(data, where) if "orientation_tool_axis" in data else None,
        frame=frame,
    )
    if count == 0:
        return skill
    snapshot = kmp.corrections_snapshot()
    for index, method in enumerate(methods):
        profile = None
        if method == "arc_bump":
            grid = data["correction_grid"][index]
            used = int(np.count_nonzero(grid)) + 1  # the grid starts at phase 0
            profile = BumpProfile(
                grid[:used].copy(),
                data["correction_arc"][index][:used].copy(),
                float(data["correction_phases"][index]),
                float(data["correction_centres"][index]),
                float(data["correction_widths"][index]),
            )
            if not (used >= 2 and np.all(np.diff(profile.grid) > 0.0) and profile.width > 0.0):
                raise InvalidFileError(f"{where}: correction {index} has a malformed bump profile")
        phase = float(data["correction_phases"][index])
        if not 0.0 <= phase <= 1.0:
            raise InvalidFileError(f"{where}: correction {index} phase {phase!r} is outside [0, 1]")
        columns = kmp.correction_columns(phase, method, profile)
        snapshot.start(phase, columns, method, profile)
    snapshot.amounts = data["correction_amounts"].astype(np.float64, copy=True)
    recomputed = sum(
        (cols @ amount for cols, amount in zip(snapshot.columns, snapshot.amounts, strict=True)),
        np.zeros((n, 3)),
    )
    stored = data["correction_weight_shift"].astype(np.float64, copy=True)
    tolerance = 1e-8 * max(1.0, float(np.abs(recomputed).max()))
    if not float(np.abs(recomputed - stored).max()) <= tolerance:
        raise InvalidFileError(
            f"{where}: correction_weight_shift does not match the corrections' amounts (corrupt file)"
        )
    snapshot.weight_shift = stored
    snapshot.active = None if active < 0 else active
    kmp.restore_corrections(snapshot)
    skill.cylinder = skill.build_cylinder()
    return skill
