"""Every loader either loads what the math can use or refuses with one line: skill files, template files,
demonstration CSVs (positions and orientations).

Hypothesis generates skill files (valid arrays with extreme or odd values: tiny, huge, negative, NaN and
infinite hyper-parameters, wrong dtypes and shapes), template TOMLs (random nesting, unknown states, odd
types, byte-order marks, huge numbers, damaged text) and demonstration CSVs (extreme numbers, odd tokens).
Each file loads or raises InvalidFileError / InvalidParameterError (InvalidDemonstrationError for
demonstrations' contents) with a one-line message naming the file; no other exception ever. A loaded skill's
predictions and cylinder are finite; a loaded template's guards run. Named cases pin the refusals of issue 19
(length scales of 1e-150 to 1e-170, a guard nested 10^5 deep, a BOM, unknown states, absurd speeds,
non-integer format versions), also through `sctqp view` and what `sctqp teleop` loads.
"""

from __future__ import annotations

import math
import subprocess
import sys
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from sctqp.demos import DemonstrationSet, OrientationDemonstrationSet
from sctqp.errors import InvalidDemonstrationError, InvalidFileError, InvalidParameterError
from sctqp.learning import HYPERPARAMETER_RANGES, KMP
from sctqp.learning.orientation import OrientationKMP
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.templates import TemplateContext
from sctqp.templates.files import (
    MAX_GUARD_DEPTH,
    StateSpec,
    TemplateSpec,
    TransitionSpec,
    build_template,
    load_template,
)

FUZZ = settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
REFUSALS = (InvalidFileError, InvalidParameterError)
GRID = np.linspace(0.0, 1.0, 17)


def _one_line(error: Exception, path: Path) -> None:
    message = str(error)
    assert "\n" not in message and message.startswith(str(path)), message
    assert len(message) < 600, message


def _refused(error: Exception, path: Path) -> None:
    """In a hypothesis test: a one-line refusal naming the file (counted in the statistics)."""
    event(f"refused: {type(error).__name__}")
    _one_line(error, path)


# --------------------------------------------------------------------------------------------- skill files
@pytest.fixture(scope="module")
def lift_skill() -> Skill:
    """A small skill (20 reference points) with an orientation model and one correction."""
    data = resources.files("sctqp.tasks.pick") / "data"
    demos = DemonstrationSet.load_csv(str(data / "pick_lift.csv"))
    orientations = OrientationDemonstrationSet.load_csv(str(data / "pick_lift_orientations.csv"))
    rng = np.random.default_rng(0)
    kmp = KMP.fit(demos, n_phases=20, rng=rng)
    orientation = OrientationKMP.fit(orientations, n_phases=20, rng=rng)
    skill = Skill(kmp, n_sections=40, name="lift", orientation=orientation)
    skill.kmp.start_correction(0.4)
    skill.kmp.apply_correction_command(np.array([0.0, 0.5, 0.0]), 0.05)
    skill.kmp.end_correction()
    return skill


@pytest.fixture(scope="module")
def skill_arrays(lift_skill: Skill, tmp_path_factory: pytest.TempPathFactory) -> dict[str, np.ndarray]:
    """The arrays of the small skill's file."""
    path = save_skill(lift_skill, tmp_path_factory.mktemp("skill") / "lift.npz")
    with np.load(path, allow_pickle=False) as archive:
        return {name: archive[name] for name in archive.files}


_EXTREME = st.sampled_from(
    [0.0, -0.0, -1.0, 1e-170, 1e-160, 1e-150, 5e-324, 1e-12, 1e300, 1e308, math.inf, -math.inf, math.nan]
)


def _in_range(name: str) -> st.SearchStrategy[float]:
    low, high, _ = HYPERPARAMETER_RANGES[name]
    return st.floats(low, high)


_HYPER_VALUE = st.one_of(st.floats(-1e9, 1e9), st.floats(allow_nan=True, allow_infinity=True))


@st.composite
def hyperparameters(draw: st.DrawFn, stored: np.ndarray) -> np.ndarray:
    """``stored`` (6,) with one to three entries replaced: by extreme values, or anywhere in their range."""
    values = stored.copy()
    names = list(HYPERPARAMETER_RANGES)
    for index in draw(st.lists(st.integers(0, 5), min_size=1, max_size=3, unique=True)):
        values[index] = draw(st.one_of(_EXTREME, _HYPER_VALUE, _in_range(names[index])))
    return values


@st.composite
def odd_array(draw: st.DrawFn, like: np.ndarray) -> np.ndarray:
    """An array of another dtype or shape than ``like``, or ``like`` scaled by an extreme factor."""
    kind = draw(st.sampled_from(["dtype", "shape", "scale", "empty", "negative"]))
    if kind == "dtype":
        dtype = draw(st.sampled_from([np.int64, np.bool_, np.complex128, np.float32, "<U3"]))
        return np.zeros(like.shape, dtype=dtype)
    if kind == "shape":
        return (
            np.zeros((*like.shape, 2)) if draw(st.booleans()) else like.reshape(-1)[: max(like.size - 1, 0)]
        )
    if kind == "empty":
        return np.zeros((0, *like.shape[1:]), dtype=like.dtype)
    if like.dtype.kind != "f":
        return -like if like.dtype.kind == "i" else like
    factor = draw(st.sampled_from([1e-300, 1e-30, 1e30, 1e300, math.inf, math.nan]))
    with np.errstate(all="ignore"):
        return -like if kind == "negative" else like * factor


_MEMBERS = [
    "kmp_hyperparameters",
    "kmp_covariance_calibrated",
    "reference_phases",
    "reference_means",
    "reference_covariances",
    "correction_amounts",
    "correction_phases",
    "n_sections",
    "confidence",
    "orientation_kmp_hyperparameters",
    "orientation_reference_covariances",
    "orientation_half_angle_limits",
]


@st.composite
def skill_changes(draw: st.DrawFn, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Changes to a valid skill file's arrays: hyper-parameters (position or orientation KMP, calibrated or
    given scale), and odd arrays in other members."""
    changes: dict[str, np.ndarray] = {}
    for prefix in ("", "orientation_"):
        if draw(st.booleans()):
            changes[f"{prefix}kmp_hyperparameters"] = draw(
                hyperparameters(arrays[f"{prefix}kmp_hyperparameters"])
            )
            changes[f"{prefix}kmp_covariance_calibrated"] = np.array(
                [draw(st.integers(0, 1))], dtype=np.int64
            )
    for name in draw(st.lists(st.sampled_from(_MEMBERS), max_size=2, unique=True)):
        changes[name] = draw(odd_array(arrays[name]))
    return changes


def _check_loaded_skill(skill: Skill) -> None:
    mean, covariance = skill.kmp.predict(GRID)
    assert np.all(np.isfinite(mean)) and np.all(np.isfinite(covariance))
    cylinder = skill.cylinder
    assert np.all(np.isfinite(cylinder.centers))
    query = cylinder.locate(cylinder.centers[len(cylinder.centers) // 2] + 1e-3)
    assert math.isfinite(query.margin) and math.isfinite(query.phase)
    if skill.orientation_model is not None:
        assert np.all(np.isfinite(skill.orientation_model.kmp.predict_mean(GRID)))


@settings(FUZZ, max_examples=100)
@given(data=st.data())
def test_generated_skill_files_load_or_are_refused_in_one_line(
    skill_arrays: dict[str, np.ndarray], tmp_path: Path, data: st.DataObject
) -> None:
    changes = data.draw(skill_changes(skill_arrays))
    path = tmp_path / "fuzzed.npz"
    np.savez(path, **(skill_arrays | changes))
    try:
        skill = load_skill(path)
    except REFUSALS as error:
        _refused(error, path)
        return
    event("loaded")
    _check_loaded_skill(skill)


_CORNERS = st.tuples(
    *(
        st.one_of(st.sampled_from(HYPERPARAMETER_RANGES[name][:2]), _in_range(name))
        for name in HYPERPARAMETER_RANGES
    ),
    st.booleans(),
)


@FUZZ
@given(corner=_CORNERS)
def test_skills_learned_anywhere_in_the_ranges_save_load_and_stay_finite(
    lift_skill: Skill, tmp_path: Path, corner: tuple
) -> None:
    """A KMP with hyper-parameters anywhere in the ranges (their ends too) is refused in one line (e.g. the
    variance floor) or gives a skill whose file loads back with finite predictions and cylinder."""
    *values, calibrated = corner
    options = dict(zip(HYPERPARAMETER_RANGES, values, strict=True))
    if calibrated:
        options["covariance_scale"] = "calibrated"
    try:
        skill = Skill(KMP(lift_skill.kmp.original_reference, **options), n_sections=40, name="corner")
    except InvalidParameterError as error:
        assert "\n" not in str(error)
        event(f"refused: {str(error)[:70]}")
        return
    event("loaded")
    _check_loaded_skill(load_skill(save_skill(skill, tmp_path / "corner.npz")))


@pytest.mark.parametrize("value", [1e-150, 1e-155, 1e-160, 1e-165, 1e-170, 1e-300, 0.0, -1.0])
@pytest.mark.parametrize(
    ("prefix", "index"), [("", 0), ("", 1), ("orientation_", 0), ("orientation_", 1)], ids=str
)
def test_tiny_length_scales_are_refused_naming_the_field_and_range(
    skill_arrays: dict[str, np.ndarray], tmp_path: Path, prefix: str, index: int, value: float
) -> None:
    hyper = skill_arrays[f"{prefix}kmp_hyperparameters"].copy()
    hyper[index] = value
    path = tmp_path / "tiny.npz"
    np.savez(path, **(skill_arrays | {f"{prefix}kmp_hyperparameters": hyper}))
    name = list(HYPERPARAMETER_RANGES)[index]
    with pytest.raises(InvalidFileError) as caught:
        load_skill(path)
    _one_line(caught.value, path)
    assert f"{prefix}kmp_hyperparameters[{index}]: {name} must be a finite number in [0.001, 10]" in str(
        caught.value
    )


@pytest.mark.parametrize(
    ("index", "value", "allowed"),
    [
        (2, 1e-9, "[1e-06, 1000]"),
        (3, 1e8, "[1e-06, 1000]"),
        (4, 1e300, "[1e-06, 2] (m/s"),
        (4, 0.0, "[1e-06, 2] (m/s"),
        (5, 1e300, "[1e-11, 1e+06]"),
    ],
)
def test_other_hyperparameters_out_of_range_are_refused(
    skill_arrays: dict[str, np.ndarray], tmp_path: Path, index: int, value: float, allowed: str
) -> None:
    hyper = skill_arrays["kmp_hyperparameters"].copy()
    hyper[index] = value
    path = tmp_path / "range.npz"
    calibrated = np.array([0], dtype=np.int64)  # the covariance scale as given, so that it is checked
    np.savez(path, **(skill_arrays | {"kmp_hyperparameters": hyper, "kmp_covariance_calibrated": calibrated}))
    with pytest.raises(InvalidFileError, match=rf"kmp_hyperparameters\[{index}\]") as caught:
        load_skill(path)
    assert allowed in str(caught.value)


# ------------------------------------------------------------------------------------------ template files
@pytest.fixture(scope="module")
def template_folder(skill_arrays: dict[str, np.ndarray], tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("template")
    np.savez(folder / "s.npz", **skill_arrays)
    return folder


_NAMES = st.sampled_from(["a", "a", "a", "b", "zz", ""])
_ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**63), 2**63 - 1),
    st.booleans(),
    st.text(max_size=4),
    st.lists(st.integers(0, 3), max_size=2),
)
_NUMBER = st.one_of(st.floats(0.001, 1.0), st.floats(0.001, 1.0), st.floats(-1.0, 4000.0), _ODD)
_LEAF = st.one_of(
    st.builds(lambda v: {"phase_reached": v}, _NUMBER),
    st.builds(lambda v: {"near_end": v}, _NUMBER),
    st.builds(lambda v: {"time_in_state": v}, _NUMBER),
    st.builds(lambda v: {"event": v}, st.one_of(_NAMES, _ODD)),
    st.builds(lambda v: {"grasp_holds": v}, st.one_of(st.booleans(), _ODD)),
    st.builds(
        lambda s, c: {"visits_at_least": {"state": s, "count": c}},
        _NAMES,
        st.one_of(st.integers(-2, 10**20), _ODD),
    ),
    st.builds(lambda k, v: {k: v}, st.sampled_from(["teleport", "event"]), _ODD),
    st.dictionaries(st.sampled_from(["event", "near_end"]), st.just("x"), min_size=2, max_size=2),
)
guards = st.recursive(
    _LEAF,
    lambda inner: st.builds(
        lambda key, items: {key: items}, st.sampled_from(["all_of", "any_of"]), st.lists(inner, max_size=3)
    ),
    max_leaves=30,
)
_MAPPING = st.one_of(
    st.just({"type": "linear", "frame": "world"}),
    st.builds(
        lambda kind, key, value: {"type": kind, key: value},
        st.sampled_from(["linear", "angular", "warp"]),
        st.sampled_from(["max_speed", "timeout", "stop_time", "deadzone", "orientation_gain", "frame"]),
        st.one_of(st.floats(0.0, 3.0), st.sampled_from([1e300, 150.0, -1.0]), _ODD),
    ),
)
_TRANSITION = st.fixed_dictionaries(
    {"target": _NAMES, "guard": guards}, optional={"description": st.one_of(st.text(max_size=5), _ODD)}
)
_STATE = st.fixed_dictionaries(
    {"name": _NAMES, "skill": st.just("s.npz"), "transitions": st.lists(_TRANSITION, max_size=2)},
    optional={"mapping": _MAPPING, "back": _NAMES, "holds": st.one_of(st.booleans(), _ODD)},
)
templates = st.fixed_dictionaries(
    {
        "format": st.sampled_from(["sctqp-template"] * 9 + ["sctqp-skill"]),
        "format_version": st.sampled_from([1] * 12 + [1.0, True, "1", 2, 0]),
        "initial": _NAMES,
        "states": st.lists(_STATE, min_size=1, max_size=2),
    }
)
_TOML_NOISE = st.one_of(
    st.text(alphabet=st.sampled_from(list("[]{}\"'#\n=,\\ a1.\ufeff")), max_size=40),
    st.sampled_from(["[", "{ a = ", "{ any_of = [", "x = [", '"[', "'''[", '"""{', "# [\n["]),
)


def _check_loaded_template(path: Path) -> None:
    try:
        loaded = load_template(path)
    except REFUSALS as error:
        _refused(error, path)
        return
    event("loaded")
    context = TemplateContext(1.0, 1.0, 0.5, 0.0, np.zeros(3), frozenset({"x"}), None, {"a": 2})
    for state in loaded.template.states:
        for transition in state.transitions:
            assert transition.guard(context) in (True, False)


@FUZZ
@given(document=templates, bom=st.booleans())
def test_generated_templates_load_or_are_refused_in_one_line(
    template_folder: Path, document: dict, bom: bool
) -> None:
    path = template_folder / "fuzzed.toml"
    path.write_text(("\ufeff" if bom else "") + tomli_w.dumps(document), encoding="utf-8")
    _check_loaded_template(path)


_VALID_TEMPLATE = (
    'format = "sctqp-template"\nformat_version = 1\ninitial = "a"\n'
    '[[states]]\nname = "a"\nskill = "s.npz"\nmapping = { type = "linear", max_speed = 0.2 }\n'
    '[[states.transitions]]\ntarget = "a"\ndescription = "x \\" [ { #"\n'
    'guard = { any_of = [{ all_of = [{ time_in_state = 2.0 }, { near_end = 0.01 }] }, { event = "go" }] }\n'
)


@FUZZ
@given(
    at=st.integers(0, len(_VALID_TEMPLATE)),
    cut=st.integers(0, 20),
    noise=_TOML_NOISE,
    repeat=st.integers(1, 3000),
)
def test_damaged_template_text_loads_or_is_refused_in_one_line(
    template_folder: Path, at: int, cut: int, noise: str, repeat: int
) -> None:
    text = _VALID_TEMPLATE[:at] + noise * repeat + _VALID_TEMPLATE[at + cut :]
    path = template_folder / "damaged.toml"
    path.write_text(text, encoding="utf-8")
    _check_loaded_template(path)


def _template(guard: str, head: str = "", state: str = "") -> str:
    return (
        f'{head}format = "sctqp-template"\nformat_version = 1\ninitial = "a"\n'
        f'[[states]]\nname = "a"\nskill = "s.npz"\n{state}'
        f'[[states.transitions]]\ntarget = "a"\nguard = {guard}\n'
    )


BAD_TEMPLATES = {
    "deep_guard": (_template("[" * 100_000 + "]" * 100_000), r"line 9: brackets nested more than 40 deep"),
    "deep_tables": (
        _template("{ any_of = [" * 1000 + '{ event = "x" }' + "]}" * 1000),
        r"brackets nested more than 40 deep; guards nest at most 16 levels",
    ),
    "just_too_deep": (
        _template("{ any_of = [" * 17 + '{ event = "x" }' + "]}" * 17),
        r"transitions\[0\]: guard nested deeper than 16 levels",
    ),
    "version_float": (
        _template('{ event = "x" }').replace("format_version = 1", "format_version = 1.0"),
        "1.0",
    ),
    "version_bool": (
        _template('{ event = "x" }').replace("format_version = 1", "format_version = true"),
        "True",
    ),
    "version_text": (
        _template('{ event = "x" }').replace("format_version = 1", 'format_version = "1"'),
        "'1'",
    ),
    "visits_unknown": (
        _template('{ visits_at_least = { state = "nope", count = 2 } }'),
        r"visits_at_least: counts the visits of unknown state 'nope'; states: 'a'",
    ),
    "back_unknown": (_template('{ event = "x" }', state='back = "zz"\n'), r"unknown state 'zz'; states: 'a'"),
    "target_unknown": (
        _template('{ event = "x" }').replace('target = "a"', 'target = "q"'),
        r"transition to unknown state 'q'; states: 'a'",
    ),
    "speed_huge": (
        _template('{ event = "x" }', state='mapping = { type = "linear", max_speed = 1e300 }\n'),
        r"mapping max_speed takes a number in \(0, 2\] \(m/s\), got 1e\+300",
    ),
    "speed_mm": (
        _template('{ event = "x" }', state='mapping = { type = "linear", max_speed = 150 }\n'),
        r"mapping max_speed takes a number in \(0, 2\] \(m/s\), got 150",
    ),
    "angular_inf": (
        _template('{ event = "x" }', state='mapping = { type = "angular", max_speed = inf }\n'),
        r"mapping max_speed takes a number in \(0, 3\] \(rad/s\), got inf",
    ),
    "timeout_huge": (
        _template('{ event = "x" }', state='mapping = { type = "linear", timeout = 1e9 }\n'),
        r"mapping timeout takes a number in \(0, 1\] \(s\)",
    ),
    "time_huge": (
        _template("{ time_in_state = 1e300 }"),
        r"time_in_state takes a number in \[0, 3600\] \(s\)",
    ),
    "near_nan": (_template("{ near_end = nan }"), r"near_end takes a number in \(0, 2\] \(m\), got nan"),
    "near_bool": (_template("{ near_end = true }"), r"near_end takes a number in \(0, 2\] \(m\), got True"),
}


@pytest.mark.parametrize("kind", list(BAD_TEMPLATES))
def test_named_bad_templates_are_refused_in_one_line(template_folder: Path, kind: str) -> None:
    text, pattern = BAD_TEMPLATES[kind]
    path = template_folder / f"{kind}.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(InvalidFileError, match=pattern) as caught:
        load_template(path)
    _one_line(caught.value, path)


def test_byte_order_mark_and_bounds_at_their_limits_load(template_folder: Path) -> None:
    state = 'mapping = { type = "linear", max_speed = 2.0, timeout = 1.0, stop_time = 1.0 }\n'
    guard = "{ all_of = [{ time_in_state = 3600 }, { near_end = 2 }, { phase_reached = 1 }] }"
    path = template_folder / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + _template(guard, state=state).encode("utf-8"))
    loaded = load_template(path)
    assert loaded.template.state_names == ["a"]
    assert loaded.template.states[0].mapping.max_speed == 2.0


def test_a_deep_guard_built_in_python_is_refused_without_recursion(template_folder: Path) -> None:
    guard: dict = {"event": "x"}
    for _ in range(100_000):
        guard = {"any_of": [guard]}
    spec = TemplateSpec("a", (StateSpec("a", "s.npz", transitions=(TransitionSpec("a", guard),)),))
    skill = load_skill(template_folder / "s.npz")
    with pytest.raises(InvalidParameterError, match=f"guard nested deeper than {MAX_GUARD_DEPTH} levels"):
        build_template(spec, {"s.npz": skill})


# ------------------------------------------------------------------------------------- demonstration CSVs
_TOKENS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-2.0, 2.0).map(repr),
    st.sampled_from(
        ["1e999", "-1e999", "nan", "+inf", "0x10", "1_000", " 1 ", "\uff11", "", "1e-320", "True"]
    ),
    st.integers(-(10**30), 10**30).map(str),
)


@st.composite
def demonstration_csv(draw: st.DrawFn, columns: int) -> str:
    """A CSV with the header and rows of ``columns`` values after the name: increasing times and plausible
    values, with some fields replaced by odd tokens."""
    rows = []
    for demo in range(draw(st.integers(1, 3))):
        for sample in range(draw(st.sampled_from([1, 2, 3, 4, 5, 6, 6, 6]))):
            if columns == 5:  # t, qw, qx, qy, qz: a unit quaternion turning about z
                angle = 0.1 * sample
                values = [repr(0.1 * sample), repr(math.cos(angle)), "0.0", "0.0", repr(math.sin(angle))]
            else:  # t, x, y, z
                values = [repr(0.1 * sample)] + [repr(0.3 + 0.01 * sample + 0.1 * i) for i in range(3)]
            for _ in range(draw(st.sampled_from([0, 0, 0, 0, 0, 0, 0, 1, 2]))):
                values[draw(st.integers(0, columns - 1))] = draw(_TOKENS)
            rows.append(",".join([f"d{demo}", *values]))
    return "\n".join(rows) + "\n"


def _check_loaded_demonstrations(loader, path: Path) -> None:
    try:
        loaded = loader(path)
    except (*REFUSALS, InvalidDemonstrationError) as error:
        _refused(error, path)
        return
    event("loaded")
    for demo in loaded:
        values = demo.positions if hasattr(demo, "positions") else demo.quaternions
        assert np.all(np.isfinite(values)) and np.all(np.diff(demo.times) > 0.0)


@FUZZ
@given(body=demonstration_csv(4), bom=st.booleans())
def test_generated_position_csvs_load_or_are_refused_in_one_line(
    tmp_path: Path, body: str, bom: bool
) -> None:
    path = tmp_path / "demos.csv"
    path.write_text(("\ufeff" if bom else "") + "demo,t,x,y,z\n" + body, encoding="utf-8")
    _check_loaded_demonstrations(DemonstrationSet.load_csv, path)


@FUZZ
@given(body=demonstration_csv(5), bom=st.booleans())
def test_generated_orientation_csvs_load_or_are_refused_in_one_line(
    tmp_path: Path, body: str, bom: bool
) -> None:
    path = tmp_path / "orientations.csv"
    path.write_text(("\ufeff" if bom else "") + "demo,t,qw,qx,qy,qz\n" + body, encoding="utf-8")
    _check_loaded_demonstrations(OrientationDemonstrationSet.load_csv, path)


# -------------------------------------------------------------------------------------------- command line
def test_view_and_teleop_refuse_a_tiny_length_scale_and_view_a_deep_template_in_one_line(
    skill_arrays: dict[str, np.ndarray], template_folder: Path, tmp_path: Path
) -> None:
    from typer.testing import CliRunner

    from sctqp.cli import app

    hyper = skill_arrays["kmp_hyperparameters"].copy()
    hyper[0] = 1e-165
    skill = tmp_path / "tiny.npz"
    np.savez(skill, **(skill_arrays | {"kmp_hyperparameters": hyper}))
    deep = template_folder / "deep_cli.toml"
    deep.write_text(BAD_TEMPLATES["deep_guard"][0], encoding="utf-8")
    for args, pattern in (
        (["view", str(skill), "-o", str(tmp_path / "v.html")], "kmp_hyperparameters[0]: length_scale"),
        (["view", str(deep), "-o", str(tmp_path / "v.html")], "brackets nested more than 40 deep"),
    ):
        result = CliRunner().invoke(app, args)
        assert result.exit_code == 2, (args, result.output, result.exception)
        lines = result.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: ") and pattern in lines[0], result.stderr
    assert not (tmp_path / "v.html").exists()
    from sctqp.teleop.session import load_source  # what `sctqp teleop` loads, after its terminal checks

    with pytest.raises(InvalidFileError, match=r"kmp_hyperparameters\[0\]"):
        load_source(skill)
    # and the command itself, with no terminal needed (--input none): one line, exit 2
    for source, pattern in ((skill, "kmp_hyperparameters[0]: length_scale"), (deep, "nested more than 40")):
        done = subprocess.run(
            [sys.executable, "-m", "sctqp.cli", "teleop", str(source), "--input", "none", "--no-view"],
            capture_output=True,
            text=True,
            timeout=120,
            stdin=subprocess.DEVNULL,
        )
        assert done.returncode == 2, (done.stdout, done.stderr)
        errors = done.stderr.strip().splitlines()
        assert len(errors) == 1 and pattern in errors[0], done.stderr
