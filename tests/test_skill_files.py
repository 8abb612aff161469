"""Skill files (NPZ) and template files (TOML): round trips give identical predictions, corrections and
guards; every bad file gives one InvalidFileError line naming the file and the problem."""

from __future__ import annotations

import re
import zipfile
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hostile_files import rewrite_npz

from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet, load_example_demonstrations
from sctqp.errors import InvalidFileError, InvalidParameterError
from sctqp.learning import KMP
from sctqp.learning.orientation import OrientationKMP
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.skills.files import SKILL_FORMAT, SKILL_FORMAT_VERSION, SKILL_FORMAT_VERSIONS_READ
from sctqp.tasks.pick import build_pick_states, manual_skill, pick_skills, pick_template_spec
from sctqp.templates import TemplateContext, anchor_skill
from sctqp.templates.files import (
    TEMPLATE_FORMAT,
    StateSpec,
    TemplateSpec,
    TransitionSpec,
    load_template,
    save_template,
    template_to_toml,
)

QUERY_PHASES = np.linspace(-0.2, 1.2, 157)


@pytest.fixture(scope="module")
def corrected_skill() -> Skill:
    """A learned skill with an ended eq. (2) correction and an active arc-bump correction."""
    skill = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(3), name="approach")
    skill.begin_correction(0.35, method="paper_eq2")
    skill.correct([0.0, 0.3, 1.0], 0.3)
    skill.end_correction()
    skill.begin_correction(0.7, width=0.08)
    skill.correct([1.0, 0.0, -0.2], 0.25)
    skill.correct([0.0, 1.0, 0.0], 0.1)
    return skill


def _assert_same_cylinder(a: GeneralizedCylinder, b: GeneralizedCylinder, points: np.ndarray) -> None:
    for field in ("phases", "centers", "tangents", "bases", "whitenings", "section_table"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    assert a.chi == b.chi
    np.testing.assert_array_equal(a.levels(points), b.levels(points))
    for point in points[::7]:
        qa, qb = a.locate(point), b.locate(point)
        assert (qa.index, qa.phase, qa.level, qa.region) == (qb.index, qb.phase, qb.level, qb.region)


def _assert_same_skill(a: Skill, b: Skill) -> None:
    assert (a.name, a.n_sections, a.confidence, a.fold_floor) == (
        b.name,
        b.n_sections,
        b.confidence,
        b.fold_floor,
    )
    mean_a, cov_a = a.kmp.predict(QUERY_PHASES)
    mean_b, cov_b = b.kmp.predict(QUERY_PHASES)
    np.testing.assert_array_equal(mean_a, mean_b)
    np.testing.assert_array_equal(cov_a, cov_b)
    np.testing.assert_array_equal(a.kmp.predict_mean(QUERY_PHASES), b.kmp.predict_mean(QUERY_PHASES))
    np.testing.assert_array_equal(
        a.kmp.predict_covariance(QUERY_PHASES), b.kmp.predict_covariance(QUERY_PHASES)
    )
    points = a.cylinder.sample_surface(300, rng=np.random.default_rng(1)) * 1.01
    _assert_same_cylinder(a.cylinder, b.cylinder, points)
    _assert_same_cylinder(a.original_cylinder, b.original_cylinder, points)
    assert len(a.kmp.corrections) == len(b.kmp.corrections)
    for (phase_a, amount_a), (phase_b, amount_b) in zip(a.kmp.corrections, b.kmp.corrections, strict=True):
        assert phase_a == phase_b
        np.testing.assert_array_equal(amount_a, amount_b)
    assert a.kmp.active_correction == b.kmp.active_correction
    assert [a.kmp.correction_method(i) for i in range(len(a.kmp.corrections))] == [
        b.kmp.correction_method(i) for i in range(len(b.kmp.corrections))
    ]
    np.testing.assert_array_equal(a.directrix_displacement(), b.directrix_displacement())
    assert (a.kmp.covariance_scale, a.kmp.correction_gain) == (b.kmp.covariance_scale, b.kmp.correction_gain)


@pytest.mark.slow
def test_round_trip_gives_identical_predictions_corrections_and_cylinder_queries(
    corrected_skill: Skill, tmp_path: Path
) -> None:
    path = save_skill(corrected_skill, tmp_path / "skill.npz")
    loaded = load_skill(path)
    _assert_same_skill(corrected_skill, loaded)
    assert loaded.correcting
    # the active correction goes on identically in both
    copy = load_skill(path)
    copy.correct([0.0, 0.0, 1.0], 0.2)
    loaded.correct([0.0, 0.0, 1.0], 0.2)
    np.testing.assert_array_equal(copy.cylinder.section_table, loaded.cylinder.section_table)
    # a second round trip of the loaded skill is the same again; the archive has no pickled member
    _assert_same_skill(loaded, load_skill(save_skill(loaded, tmp_path / "again.npz")))
    with np.load(path, allow_pickle=False) as archive:
        assert str(archive["format"][0]) == SKILL_FORMAT
        assert int(archive["format_version"][0]) == SKILL_FORMAT_VERSION
        assert all(archive[name].dtype.kind != "O" for name in archive.files)


def test_round_trip_without_corrections_and_with_a_fixed_covariance_scale(
    tmp_path: Path, example_kmp: KMP
) -> None:
    plain = Skill(example_kmp.copy(), n_sections=57, confidence=0.9, name="plain")
    _assert_same_skill(plain, load_skill(save_skill(plain, tmp_path / "plain")))  # .npz appended
    assert (tmp_path / "plain.npz").is_file()
    fixed = KMP(example_kmp.reference, covariance_scale=0.5 * example_kmp.covariance_scale, length_scale=0.09)
    skill = Skill(fixed, n_sections=80, name="fixed")
    loaded = load_skill(save_skill(skill, tmp_path / "fixed.npz"))
    _assert_same_skill(skill, loaded)
    assert loaded.kmp.covariance_scale == 0.5 * example_kmp.covariance_scale


def test_a_skill_with_via_points_is_refused_before_writing(tmp_path: Path, example_kmp: KMP) -> None:
    kmp = example_kmp.copy()
    kmp.add_via_point(0.5, kmp.predict_mean([0.5])[0] + 0.01, 1e-4 * np.eye(3))
    with pytest.raises(InvalidParameterError, match="via-points"):
        save_skill(Skill(kmp), tmp_path / "via.npz")
    assert not (tmp_path / "via.npz").exists()
    with pytest.raises(InvalidParameterError, match="must be a Skill"):
        save_skill(kmp, tmp_path / "kmp.npz")  # type: ignore[arg-type]


def test_reprs_say_what_the_objects_are(corrected_skill: Skill) -> None:
    text = repr(corrected_skill)
    assert text.startswith("Skill(name='approach', KMP N=100 D=3, 200 sections at confidence 0.95")
    assert "2 correction(s), #1 active" in text and " m)" in text
    cylinder = repr(corrected_skill.cylinder)
    assert re.fullmatch(
        r"GeneralizedCylinder\(200 sections, directrix 0\.\d{3} m from \[.*\] to \[.*\] m, section semi-axes "
        r"\d+\.\d-\d+\.\d mm at confidence 0\.95\)",
        cylinder,
    ), cylinder


# --- bad skill files ----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def skill_file(corrected_skill: Skill, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return save_skill(corrected_skill, tmp_path_factory.mktemp("skill") / "good.npz")


def _bad_skill_file(kind: str, good: Path, folder: Path) -> Path:
    path = folder / f"{kind}.npz"
    data = good.read_bytes()
    if kind == "missing":
        return path
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "text":
        path.write_text("this is not a skill\n")
    elif kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "corrupt":
        middle = len(data) // 2
        path.write_bytes(
            data[:middle] + bytes(b ^ 0xFF for b in data[middle : middle + 64]) + data[middle + 64 :]
        )
    elif kind == "demonstrations":
        load_example_demonstrations().save_npz(path)
    elif kind == "other_format":
        rewrite_npz(good, path, format=np.array(["sctqp-template"]))
    elif kind == "other_version":
        rewrite_npz(good, path, format_version=np.array([SKILL_FORMAT_VERSION + 1]))
    elif kind == "missing_member":
        rewrite_npz(good, path, reference_means=None)
    elif kind == "pickled":
        with zipfile.ZipFile(good) as archive, zipfile.ZipFile(path, "w") as out:
            for info in archive.infolist():
                if info.filename != "name.npy":
                    out.writestr(info, archive.read(info))
            import io

            buffer = io.BytesIO()
            np.save(buffer, np.array([{"evil": 1}], dtype=object), allow_pickle=True)
            out.writestr("name.npy", buffer.getvalue())
    elif kind == "nan":
        with np.load(good, allow_pickle=False) as archive:
            means = archive["reference_means"].copy()
        means[3, 1] = np.nan
        rewrite_npz(good, path, reference_means=means)
    elif kind == "row_mismatch":
        with np.load(good, allow_pickle=False) as archive:
            means = archive["reference_means"][:-1].copy()
        rewrite_npz(good, path, reference_means=means)
    elif kind == "tampered_corrections":
        with np.load(good, allow_pickle=False) as archive:
            amounts = archive["correction_amounts"] * 2.0
        rewrite_npz(good, path, correction_amounts=amounts)
    elif kind == "bad_method":
        rewrite_npz(good, path, correction_methods=np.array(["paper_eq2", "teleport"]))
    elif kind == "bad_hyperparameters":
        with np.load(good, allow_pickle=False) as archive:
            hyper = archive["kmp_hyperparameters"].copy()
        hyper[0] = -1.0
        rewrite_npz(good, path, kmp_hyperparameters=hyper)
    else:
        raise AssertionError(kind)
    return path


BAD_SKILL_FILES = {
    "missing": r"no such file",
    "directory": r"is a directory",
    "empty": r"empty file",
    "text": r"not an NPZ \(zip\) archive \(looks like text\)",
    "truncated": r"corrupt or truncated zip archive",
    "corrupt": r"corrupt|truncated|CRC|not a valid",
    "demonstrations": rf"not a {SKILL_FORMAT} file, missing a format and format_version field",
    "other_format": rf"format 'sctqp-template', not a '{SKILL_FORMAT}' file",
    "other_version": (
        rf"format version {SKILL_FORMAT_VERSION + 1}; this sctqp reads versions "
        rf"{', '.join(str(v) for v in SKILL_FORMAT_VERSIONS_READ)}"
    ),
    "missing_member": r"missing the arrays of a sctqp-skill file \(reference_means\)",
    "pickled": r"array 'name': holds Python objects",
    "nan": r"holds NaN or infinite values",
    "row_mismatch": r"reference_means has 99 rows, reference_phases 100",
    "tampered_corrections": r"correction_weight_shift does not match",
    "bad_method": r"unknown correction method\(s\) \['teleport'\]",
    "bad_hyperparameters": r"kmp_hyperparameters\[0\]: length_scale must be a finite number in \[0.001, 10\]",
}


@pytest.mark.slow
@pytest.mark.parametrize("kind", list(BAD_SKILL_FILES))
def test_every_bad_skill_file_gives_one_line_naming_the_file(
    kind: str, skill_file: Path, tmp_path: Path
) -> None:
    path = _bad_skill_file(kind, skill_file, tmp_path)
    with pytest.raises(InvalidFileError) as caught:
        load_skill(path)
    message = str(caught.value)
    assert "\n" not in message
    assert message.startswith(str(path)), message
    assert re.search(BAD_SKILL_FILES[kind], message), message


# --- template files -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pick(tmp_path_factory: pytest.TempPathFactory):
    """The pick template's skills anchored at a bottle, saved as a template folder; (folder, skills, toml)."""
    approach = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0), name="approach")
    learned = pick_skills(0)
    base = np.array([0.6, 0.0, 0.0])
    skills = {
        "approach": approach,
        "descend": anchor_skill(learned["descend"], np.eye(3), base),
        "lift": anchor_skill(learned["lift"], np.eye(3), base),
    }
    folder = tmp_path_factory.mktemp("template")
    files = {f"{name}.npz": skill for name, skill in skills.items()}
    files["manual.npz"] = manual_skill()
    path = save_template(folder / "pick.toml", pick_template_spec(), files)
    return folder, skills, path


def _contexts(rng: np.random.Generator, goal: np.ndarray) -> list[TemplateContext]:
    contexts = []
    for _ in range(400):
        near = goal + rng.normal(0.0, 0.015, 3)
        contexts.append(
            TemplateContext(
                time=float(rng.uniform(0, 20)),
                time_in_state=float(rng.uniform(0.0, 12.0)),
                phase=float(rng.uniform(0.0, 1.0)),
                margin=float(rng.uniform(-1, 1)),
                ee_position=near,
                events=frozenset(
                    rng.choice(["gripper", "bumped", "x"], size=rng.integers(0, 2), replace=False)
                ),
                holding=(None, True, False)[int(rng.integers(0, 3))],
                visits={"release": int(rng.integers(0, 3))},
            )
        )
    return contexts


@pytest.mark.slow
def test_template_round_trip_builds_the_same_state_machine(pick) -> None:
    _, skills, path = pick
    loaded = load_template(path)
    reference = build_pick_states(skills, user_gripper=False)
    assert loaded.template.state_names == reference.state_names
    assert loaded.template.initial == reference.initial
    assert (
        loaded.skills["grasp"] is loaded.skills["descend"] and loaded.skills["hold"] is loaded.skills["lift"]
    )
    rng = np.random.default_rng(5)
    for mine, theirs in zip(loaded.template.states, reference.states, strict=True):
        assert (mine.name, mine.gripper, mine.back, mine.holds) == (
            theirs.name,
            theirs.gripper,
            theirs.back,
            theirs.holds,
        )
        assert type(mine.mapping) is type(theirs.mapping) and mine.mapping.frame == theirs.mapping.frame
        assert mine.mapping.max_speed == theirs.mapping.max_speed
        assert [(t.target, t.description) for t in mine.transitions] == [
            (t.target, t.description) for t in theirs.transitions
        ]
        np.testing.assert_array_equal(
            mine.skill.kmp.predict_mean(QUERY_PHASES), theirs.skill.kmp.predict_mean(QUERY_PHASES)
        )
        fired = 0
        for context in _contexts(rng, theirs.skill.cylinder.centers[-1]):
            got = [t.guard(context) for t in mine.transitions]
            want = [t.guard(context) for t in theirs.transitions]
            assert got == want, (mine.name, context)
            fired += any(want)
        if theirs.transitions:
            assert 0 < fired < 400, mine.name  # the sampled contexts exercise both outcomes
    # writing the loaded spec again gives the same text
    assert template_to_toml(loaded.spec) == path.read_text()


def test_template_with_a_custom_mapping_and_nested_guards(pick, tmp_path: Path) -> None:
    _, skills, _ = pick
    spec = TemplateSpec(
        "a",
        (
            StateSpec(
                "a",
                "s.npz",
                {"type": "linear", "frame": "tool", "max_speed": 0.08, "deadzone": 0.1},
                (TransitionSpec("b", {"all_of": [{"event": "go"}, {"time_in_state": 1.5}]}, 'say "go"'),),
            ),
            StateSpec("b", "s.npz", {"type": "angular", "max_speed": 0.3}, back="a", holds=True),
        ),
    )
    loaded = load_template(save_template(tmp_path / "custom.toml", spec, {"s.npz": skills["approach"]}))
    first, second = loaded.template.states
    assert first.mapping.frame == "tool" and first.mapping.max_speed == 0.08
    assert second.mapping.max_speed == 0.3 and second.holds and second.back == "a"
    (transition,) = first.transitions
    assert transition.description == 'say "go"'
    context = TemplateContext(0.0, 2.0, 0.1, 0.0, np.zeros(3), frozenset({"go"}))
    assert transition.guard(context)
    assert not transition.guard(TemplateContext(0.0, 1.0, 0.1, 0.0, np.zeros(3), frozenset({"go"})))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    with pytest.raises(InvalidParameterError, match=r"'s\.npz' is neither given nor in"):
        save_template(elsewhere / "custom.toml", spec)
    assert list(elsewhere.iterdir()) == []  # checked before writing
    assert load_template(save_template(tmp_path / "again.toml", spec)).template.state_names == ["a", "b"]


GOOD_HEAD = f'format = "{TEMPLATE_FORMAT}"\nformat_version = 1\ninitial = "a"\n'
GOOD_STATE = '[[states]]\nname = "a"\nskill = "s.npz"\n'
BAD_TEMPLATES = {
    "not_toml": ("format = \n[[", r"not valid TOML"),
    "other_format": (
        'format = "sctqp-skill"\nformat_version = 1\n',
        r"format 'sctqp-skill', not a 'sctqp-template'",
    ),
    "other_version": (
        f'format = "{TEMPLATE_FORMAT}"\nformat_version = 7\n',
        r"format version 7; this sctqp reads 1",
    ),
    "no_states": (GOOD_HEAD, r"needs at least one \[\[states\]\] table"),
    "unknown_key": (
        GOOD_HEAD + GOOD_STATE + "colour = 3\n",
        r"states\[0\] \('a'\): unknown key\(s\) \['colour'\]",
    ),
    "bad_gripper": (GOOD_HEAD + GOOD_STATE + 'gripper = "squeeze"\n', r"gripper must be 'open' or 'close'"),
    "bad_mapping": (
        GOOD_HEAD + GOOD_STATE + 'mapping = { type = "warp" }\n',
        r"mapping must be a table with type",
    ),
    "mapping_option": (
        GOOD_HEAD + GOOD_STATE + 'mapping = { type = "linear", speed = 1 }\n',
        r"state 'a': mapping: .*unexpected keyword argument 'speed'",
    ),
    "mapping_value": (
        GOOD_HEAD + GOOD_STATE + 'mapping = { type = "linear", max_speed = -1.0 }\n',
        r"states\[0\] \('a'\): mapping max_speed takes a number in \(0, 2\] \(m/s\), got -1\.0",
    ),
    "unknown_guard": (
        GOOD_HEAD + GOOD_STATE + '[[states.transitions]]\ntarget = "a"\nguard = { teleported = 1 }\n',
        r"transitions\[0\]: unknown guard 'teleported'",
    ),
    "guard_value": (
        GOOD_HEAD + GOOD_STATE + '[[states.transitions]]\ntarget = "a"\nguard = { phase_reached = 2.0 }\n',
        r"\('a'\) transitions\[0\]: phase_reached takes a number in \[0, 1\] \(a phase\), got 2\.0",
    ),
    "unknown_target": (
        GOOD_HEAD + GOOD_STATE + '[[states.transitions]]\ntarget = "zz"\nguard = { event = "x" }\n',
        r"transition to unknown state 'zz'",
    ),
    "unknown_initial": (GOOD_HEAD.replace('"a"', '"q"') + GOOD_STATE, r"initial state 'q' is not one of"),
    "missing_skill": (
        GOOD_HEAD + GOOD_STATE.replace("s.npz", "gone.npz"),
        r"state 'a': skill file: .*gone.npz: no such file",
    ),
    "bad_skill": (
        GOOD_HEAD + GOOD_STATE.replace("s.npz", "junk.npz"),
        r"state 'a': skill file: .*junk.npz: not an NPZ",
    ),
    "not_utf8": ('format = "\xff"', r"not UTF-8 text"),
}


@pytest.mark.parametrize("kind", list(BAD_TEMPLATES))
def test_every_bad_template_file_gives_one_line_naming_the_file(
    kind: str, pick, tmp_path: Path, skill_file: Path
) -> None:
    text, pattern = BAD_TEMPLATES[kind]
    (tmp_path / "s.npz").write_bytes(skill_file.read_bytes())
    (tmp_path / "junk.npz").write_text("junk")
    path = tmp_path / f"{kind}.toml"
    if kind == "not_utf8":
        path.write_bytes(text.encode("latin-1"))
    else:
        path.write_text(text)
    with pytest.raises(InvalidFileError) as caught:
        load_template(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path)), message
    assert re.search(pattern, message), message


def test_template_file_that_is_missing_a_directory_or_a_skill_archive(
    tmp_path: Path, skill_file: Path
) -> None:
    for path, pattern in (
        (tmp_path / "none.toml", r"no such file"),
        (tmp_path, r"is a directory"),
        (skill_file, r"is a zip archive \(a skill .npz\?\), not a TOML template"),
    ):
        with pytest.raises(InvalidFileError, match=pattern) as caught:
            load_template(path)
        assert "\n" not in str(caught.value)


# ---------------------------------------------------------------- orientation
def _pick_lift() -> tuple[DemonstrationSet, OrientationDemonstrationSet]:
    data = resources.files("sctqp.tasks.pick") / "data"
    return (
        DemonstrationSet.load_csv(str(data / "pick_lift.csv")),
        OrientationDemonstrationSet.load_csv(str(data / "pick_lift_orientations.csv")),
    )


@pytest.fixture(scope="module")
def oriented_skill() -> Skill:
    positions, orientations = _pick_lift()
    return Skill.learn(positions, orientations=orientations, rng=np.random.default_rng(0), name="lift")


def _assert_same_orientation(a: Skill, b: Skill) -> None:
    model_a, model_b = a.orientation_model, b.orientation_model
    assert (
        model_a is not None
        and model_b is not None
        and a.orientation is not None
        and b.orientation is not None
    )
    np.testing.assert_array_equal(model_a.reference_quaternion, model_b.reference_quaternion)
    np.testing.assert_array_equal(model_a.tool_axis, model_b.tool_axis)
    assert (model_a.min_half_angle, model_a.max_half_angle, model_a.n_track_samples) == (
        model_b.min_half_angle,
        model_b.max_half_angle,
        model_b.n_track_samples,
    )
    for got, want in zip(model_a.predict(QUERY_PHASES), model_b.predict(QUERY_PHASES), strict=True):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(
        model_a.body_covariance(QUERY_PHASES), model_b.body_covariance(QUERY_PHASES)
    )
    np.testing.assert_array_equal(a.orientation.quaternions, b.orientation.quaternions)
    np.testing.assert_array_equal(a.orientation.half_angles, b.orientation.half_angles)
    np.testing.assert_array_equal(a.orientation.tool_axis, b.orientation.tool_axis)
    out_a, out_b = np.empty((3, 3)), np.empty((3, 3))
    for phase in np.linspace(-0.1, 1.1, 41):
        assert a.orientation.orientation_at(phase, out_a) == b.orientation.orientation_at(phase, out_b)
        np.testing.assert_array_equal(out_a, out_b)


def test_round_trip_keeps_the_orientation(oriented_skill: Skill, tmp_path: Path) -> None:
    loaded = load_skill(save_skill(oriented_skill, tmp_path / "lift.npz"))
    _assert_same_skill(oriented_skill, loaded)
    _assert_same_orientation(oriented_skill, loaded)
    # other cone settings and a fixed covariance scale survive too
    _, orientations = _pick_lift()
    model = OrientationKMP.fit(
        orientations,
        rng=np.random.default_rng(0),
        tool_axis=[1.0, 0.0, 0.0],
        min_half_angle=0.01,
        max_half_angle=0.3,
        n_track_samples=57,
        covariance_scale=1e-4,
        n_phases=60,
    )
    custom = Skill(oriented_skill.kmp.copy(), confidence=0.8, orientation=model, name="custom")
    again = load_skill(save_skill(custom, tmp_path / "custom.npz"))
    _assert_same_orientation(custom, again)
    assert again.orientation is not None and again.orientation.n_samples == 57


def test_version_1_files_without_orientation_still_load(corrected_skill: Skill, tmp_path: Path) -> None:
    assert SKILL_FORMAT_VERSIONS_READ == (1, 2, 3)
    current = save_skill(corrected_skill, tmp_path / "v2.npz")
    old = rewrite_npz(current, tmp_path / "v1.npz", format_version=np.array([1]))
    loaded = load_skill(old)
    _assert_same_skill(corrected_skill, loaded)
    assert loaded.orientation is None and loaded.orientation_model is None


def test_a_skill_whose_orientation_kmp_has_corrections_is_not_saved(
    oriented_skill: Skill, tmp_path: Path
) -> None:
    model = oriented_skill.orientation_model
    assert model is not None
    tangent = model.kmp.copy()
    tangent.start_correction(0.5)
    tangent.apply_correction_command([1.0, 0.0, 0.0], 0.1)
    changed = Skill(
        oriented_skill.kmp, orientation=OrientationKMP(tangent, model.reference_quaternion), name="changed"
    )
    with pytest.raises(InvalidParameterError, match="orientation KMP has via-points or corrections"):
        save_skill(changed, tmp_path / "changed.npz")
    assert not (tmp_path / "changed.npz").exists()


BAD_ORIENTATION_FILES = {
    "partial": (
        {"orientation_tool_axis": None},
        r"missing part of the orientation arrays \(orientation_tool_axis\)",
    ),
    "zero_axis": (
        {"orientation_tool_axis": np.zeros(3)},
        r"holds values a skill cannot have \(tool_axis must be a non-zero",
    ),
    "nan": (
        {"orientation_reference_quaternion": np.array([np.nan, 0.0, 0.0, 1.0])},
        r"holds NaN or infinite",
    ),
    "rows": ("rows", r"orientation_reference_means has 99 rows, orientation_reference_phases 100"),
    "limits": (
        {"orientation_half_angle_limits": np.array([0.5, 0.1])},
        r"min_half_angle \(0\.5 rad\) must not exceed max_half_angle",
    ),
}


@pytest.mark.parametrize("kind", list(BAD_ORIENTATION_FILES))
def test_bad_orientation_members_give_one_line_naming_the_file(
    kind: str, oriented_skill: Skill, tmp_path: Path
) -> None:
    good = save_skill(oriented_skill, tmp_path / "good.npz")
    changes, pattern = BAD_ORIENTATION_FILES[kind]
    if changes == "rows":
        with np.load(good, allow_pickle=False) as archive:
            changes = {"orientation_reference_means": archive["orientation_reference_means"][:-1].copy()}
    path = rewrite_npz(good, tmp_path / f"{kind}.npz", **changes)
    with pytest.raises(InvalidFileError) as caught:
        load_skill(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path)), message
    assert re.search(pattern, message), message
