"""Template files: a :class:`~sctqp.templates.SharedControlTemplate` as TOML, its skills as skill files.

Format ``sctqp-template`` version 1::

    format = "sctqp-template"
    format_version = 1
    initial = "approach"

    [[states]]
    name = "approach"
    skill = "my_approach.npz"       # a skill file (sctqp.skills.files), relative to the TOML file
    mapping = { type = "linear", frame = "world" }   # or type = "angular"; other keys: the mapping's options
    gripper = "open"                # optional: "open" or "close", taken on entry
    back = "approach"               # optional: the state step_back() returns to
    holds = false                   # optional: the arm holds in this state
    user_gripper = false            # optional: the user's button drives the gripper here (a manual fallback)

    [[states.transitions]]
    target = "descend"
    description = "above the object"
    guard = { any_of = [{ all_of = [{ phase_reached = 0.5 }, { near_end = 0.008 }] }, { event = "go" }] }

A guard is a table with one key: ``phase_reached`` (phase in [0, 1]), ``near_end`` (m, to the end of the
state's own skill), ``time_in_state`` (s), ``stalled_for`` (s the user pushed without progress),
``event`` (a name), ``grasp_holds`` (true or false: the grasp sensor's verdict), ``visits_at_least``
(``{ state = "release", count = 2 }``), ``all_of`` or ``any_of`` (a list of guards).
States that name the same skill file share one :class:`~sctqp.skills.Skill`. Reading uses :mod:`tomllib`
(a UTF-8 byte-order mark is skipped); writing uses tomli-w.

Reading refuses, with one line naming the file and the place, what the template cannot use: a
``format_version`` that is not the integer 1, guards nested deeper than :data:`MAX_GUARD_DEPTH` (checked on
the text before parsing, and on entry to every level), a state named (``initial``, a transition's
``target``, ``back``, ``visits_at_least``) that does not exist, and numbers outside their physical bounds:
``near_end`` in (0, :data:`MAX_NEAR_END`] m, ``time_in_state`` in [0, :data:`MAX_STATE_TIME`] s, a mapping's
speeds up to :data:`MAX_LINEAR_SPEED` m/s and :data:`MAX_ANGULAR_SPEED` rad/s, its times up to
:data:`MAX_INPUT_TIME` s (docs/decisions/0105-template-file-bounds.md).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomli_w
import tomllib

from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping
from sctqp.demos.fileio import check_readable_file, checked_path, describe_path, open_for_writing, read_head
from sctqp.errors import InvalidFileError, InvalidParameterError, SctqpError
from sctqp.skills import Skill, load_skill, save_skill
from sctqp.templates.file_checks import (
    MAX_ANGULAR_SPEED,
    MAX_GUARD_DEPTH,
    MAX_INPUT_TIME,
    MAX_LINEAR_SPEED,
    MAX_NEAR_END,
    MAX_ORIENTATION_GAIN,
    MAX_STATE_TIME,
    MAX_TOML_NESTING,
    check_guard,
    check_mapping,
    check_nesting,
    guard_states,
)
from sctqp.templates.file_checks import fail as _fail
from sctqp.templates.guards import (
    Guard,
    all_of,
    any_of,
    event,
    grasp_holds,
    near_end,
    phase_reached,
    stalled_for,
    time_in_state,
    visits_at_least,
)
from sctqp.templates.states import InputMapping, TemplateState, Transition
from sctqp.templates.template import SharedControlTemplate

__all__ = [
    "MAX_ANGULAR_SPEED",
    "MAX_GUARD_DEPTH",
    "MAX_INPUT_TIME",
    "MAX_LINEAR_SPEED",
    "MAX_NEAR_END",
    "MAX_ORIENTATION_GAIN",
    "MAX_STATE_TIME",
    "MAX_TEMPLATE_BYTES",
    "MAX_TOML_NESTING",
    "TEMPLATE_FORMAT",
    "TEMPLATE_FORMAT_VERSION",
    "LoadedTemplate",
    "StateSpec",
    "TemplateSpec",
    "TransitionSpec",
    "build_template",
    "load_template",
    "save_template",
    "template_to_toml",
]

TEMPLATE_FORMAT = "sctqp-template"
"""The ``format`` field of a template file."""
TEMPLATE_FORMAT_VERSION = 1
"""The ``format_version`` this code writes and reads."""
MAX_TEMPLATE_BYTES = 1_000_000
"""Largest template file read (bytes)."""
_STATE_KEYS = ("name", "skill", "mapping", "gripper", "back", "holds", "user_gripper", "transitions")
_TRANSITION_KEYS = ("target", "guard", "description")
_MAPPINGS = {"linear": LinearVelocityMapping, "angular": AngularVelocityMapping}


@dataclass(frozen=True)
class TransitionSpec:
    """A transition as written in the file: ``target`` state, ``guard`` (a one-key table, see the module
    docstring), ``description``."""

    target: str
    guard: Mapping[str, Any]
    description: str = ""


@dataclass(frozen=True)
class StateSpec:
    """A state as written in the file; ``skill`` is a skill file path relative to the template file."""

    name: str
    skill: str
    mapping: Mapping[str, Any] = field(default_factory=lambda: {"type": "linear", "frame": "world"})
    transitions: tuple[TransitionSpec, ...] = ()
    gripper: str | None = None
    back: str | None = None
    holds: bool = False
    user_gripper: bool = False


@dataclass(frozen=True)
class TemplateSpec:
    """A template as written in the file: its ``states`` and the ``initial`` state's name."""

    initial: str
    states: tuple[StateSpec, ...]


@dataclass
class LoadedTemplate:
    """What :func:`load_template` returns: the built ``template``, the ``skills`` by state name (states naming
    the same file share the Skill), the ``spec`` as read and the ``path`` of the file."""

    template: SharedControlTemplate
    skills: dict[str, Skill]
    spec: TemplateSpec
    path: Path


# --- writing ------------------------------------------------------------------------------------------------


def _finite_values(value: Any, what: str) -> Any:
    """``value`` with tuples as lists, refusing what TOML files of this format cannot hold (non-finite
    numbers, other types)."""
    if isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InvalidParameterError(f"{what} must be finite to be written, got {value!r}")
        return value
    if isinstance(value, Mapping):
        return {str(k): _finite_values(v, f"{what}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_values(v, f"{what}[]") for v in value]
    raise InvalidParameterError(f"{what}: cannot write a {type(value).__name__} to TOML")


def _state_table(state: StateSpec) -> dict[str, Any]:
    table: dict[str, Any] = {"name": state.name, "skill": state.skill, "mapping": dict(state.mapping)}
    if state.gripper is not None:
        table["gripper"] = state.gripper
    if state.back is not None:
        table["back"] = state.back
    table["holds"] = state.holds
    if state.user_gripper:
        table["user_gripper"] = True
    if state.transitions:
        table["transitions"] = [
            {"target": t.target, "description": t.description, "guard": dict(t.guard)}
            for t in state.transitions
        ]
    return _finite_values(table, f"state {state.name!r}")


def template_to_toml(spec: TemplateSpec) -> str:
    """The TOML text of ``spec`` (format ``sctqp-template`` version 1), written by tomli-w."""
    if not isinstance(spec, TemplateSpec):
        raise InvalidParameterError(f"spec must be a TemplateSpec, got {type(spec).__name__}")
    _check_spec(spec)
    document = {
        "format": TEMPLATE_FORMAT,
        "format_version": TEMPLATE_FORMAT_VERSION,
        "initial": _finite_values(spec.initial, "initial"),
        "states": [_state_table(state) for state in spec.states],
    }
    return tomli_w.dumps(document)


def save_template(
    path: str | os.PathLike[str], spec: TemplateSpec, skills: Mapping[str, Skill] | None = None
) -> Path:
    """Write ``spec`` as TOML to ``path`` and each of ``skills`` (skill file name -> Skill, names relative
    to the TOML's folder, as the states name them) beside it. Returns the TOML's path.

    The spec is checked first (it must build a template with these skills or the skill files already there).

    Raises:
        InvalidParameterError: a malformed spec, a skill that is not a Skill. InvalidFileError: unwritable.
    """
    target = checked_path(path)
    text = template_to_toml(spec)
    folder = target.parent
    given = dict(skills or {})
    for name, skill in given.items():
        if not isinstance(skill, Skill):
            raise InvalidParameterError(f"skills[{name!r}] must be a Skill, got {type(skill).__name__}")
    missing = sorted({s.skill for s in spec.states} - set(given))
    for name in missing:
        if not (folder / name).is_file():
            raise InvalidParameterError(f"state skill file {name!r} is neither given nor in {folder}")
    _parse(tomllib.loads(text), describe_path(target))  # the written text reads back
    for name, skill in given.items():
        save_skill(skill, folder / name)
    with open_for_writing(target, "template TOML", binary=False) as handle:
        handle.write(text)
    return target


# --- reading ------------------------------------------------------------------------------------------------


def _string(where: str, table: Mapping[str, Any], key: str, *, required: bool = True) -> str | None:
    if key not in table:
        if required:
            raise _fail(where, f"missing key {key!r}")
        return None
    value = table[key]
    if not (isinstance(value, str) and value):
        raise _fail(where, f"{key} must be a non-empty string, got {value!r:.60}")
    return value


def _check_keys(where: str, table: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(table) - set(allowed))
    if unknown:
        raise _fail(where, f"unknown key(s) {unknown}; allowed: {', '.join(allowed)}")


def _check_state_names(where: str, spec: TemplateSpec) -> None:
    """Every state the spec names (initial, targets, back, visits_at_least) exists."""
    known = [state.name for state in spec.states]
    listed = ", ".join(repr(name) for name in known)
    if len(listed) > 160:
        listed = listed[:157] + "..."
    duplicates = sorted({name for name in known if known.count(name) > 1})
    if duplicates:
        raise _fail(where, f"state names must be unique; repeated: {duplicates!r:.80}")
    if spec.initial not in known:
        raise _fail(where, f"initial state {spec.initial!r:.60} is not one of the states: {listed}")
    for index, state in enumerate(spec.states):
        at = f"{where}: states[{index}] ({state.name!r:.60})"
        if state.back is not None and state.back not in known:
            raise _fail(at, f"back: steps back to unknown state {state.back!r:.60}; states: {listed}")
        for number, transition in enumerate(state.transitions):
            there = f"{at} transitions[{number}]"
            if transition.target not in known:
                raise _fail(
                    there, f"target: transition to unknown state {transition.target!r:.60}; states: {listed}"
                )
            for name in guard_states(transition.guard):
                if name not in known:
                    raise _fail(
                        there,
                        f"visits_at_least: counts the visits of unknown state {name!r:.60}; states: {listed}",
                    )


def _parse(document: Mapping[str, Any], where: str) -> TemplateSpec:
    """A TemplateSpec from a parsed TOML document (format, version, keys and types checked)."""
    name = document.get("format")
    if name != TEMPLATE_FORMAT:
        raise _fail(where, f"format {name!r:.60}, not a {TEMPLATE_FORMAT!r} file")
    version = document.get("format_version")
    if type(version) is not int or version != TEMPLATE_FORMAT_VERSION:  # not 1.0, true or "1"
        raise _fail(
            where,
            f"{TEMPLATE_FORMAT} format version {version!r:.30}; this sctqp reads {TEMPLATE_FORMAT_VERSION} "
            "(an integer)",
        )
    _check_keys(where, document, ("format", "format_version", "initial", "states"))
    initial = _string(where, document, "initial")
    states_table = document.get("states")
    if not (isinstance(states_table, list) and states_table):
        raise _fail(where, "needs at least one [[states]] table")
    states = []
    for index, table in enumerate(states_table):
        at = f"{where}: states[{index}]"
        if not isinstance(table, Mapping):
            raise _fail(at, "must be a table")
        state_name = _string(at, table, "name")
        at = f"{at} ({state_name!r})"
        _check_keys(at, table, _STATE_KEYS)
        skill = _string(at, table, "skill")
        mapping = table.get("mapping", {"type": "linear", "frame": "world"})
        check_mapping(at, mapping)
        gripper = _string(at, table, "gripper", required=False)
        if gripper not in (None, "open", "close"):
            raise _fail(at, f"gripper must be 'open' or 'close', got {gripper!r:.30}")
        holds = table.get("holds", False)
        if not isinstance(holds, bool):
            raise _fail(at, f"holds must be true or false, got {holds!r:.30}")
        user_gripper = table.get("user_gripper", False)
        if not isinstance(user_gripper, bool):
            raise _fail(at, f"user_gripper must be true or false, got {user_gripper!r:.30}")
        transitions = []
        raw = table.get("transitions", [])
        if not isinstance(raw, list):
            raise _fail(at, "transitions must be an array of tables ([[states.transitions]])")
        for number, item in enumerate(raw):
            there = f"{at} transitions[{number}]"
            if not isinstance(item, Mapping):
                raise _fail(there, "must be a table")
            _check_keys(there, item, _TRANSITION_KEYS)
            if "guard" not in item:
                raise _fail(there, "missing key 'guard'")
            check_guard(there, item["guard"])
            description = item.get("description", "")
            if not isinstance(description, str):
                raise _fail(there, f"description must be a string, got {description!r:.30}")
            target = _string(there, item, "target")
            transitions.append(TransitionSpec(target, item["guard"], description))
        states.append(
            StateSpec(
                state_name,
                skill,
                dict(mapping),
                tuple(transitions),
                gripper,
                _string(at, table, "back", required=False),
                holds,
                user_gripper,
            )
        )
    spec = TemplateSpec(initial, tuple(states))  # type: ignore[arg-type]
    _check_state_names(where, spec)
    return spec


def _guard(spec: Mapping[str, Any], skill: Skill) -> Guard:
    ((key, value),) = spec.items()
    if key == "all_of":
        return all_of(*(_guard(inner, skill) for inner in value))
    if key == "any_of":
        return any_of(*(_guard(inner, skill) for inner in value))
    if key == "near_end":
        return near_end(skill, value)
    if key == "visits_at_least":
        return visits_at_least(value["state"], value["count"])
    return {
        "phase_reached": phase_reached,
        "time_in_state": time_in_state,
        "stalled_for": stalled_for,
        "event": event,
        "grasp_holds": grasp_holds,
    }[key](value)


def _mapping(spec: Mapping[str, Any], where: str) -> InputMapping:
    options = {k: v for k, v in spec.items() if k != "type"}
    try:
        return _MAPPINGS[spec["type"]](**options)
    except TypeError as error:
        raise _fail(where, f"mapping: {error}") from None


def build_template(spec: TemplateSpec, skills: Mapping[str, Skill]) -> SharedControlTemplate:
    """The template ``spec`` describes, on ``skills`` (skill file name, as the states name them -> Skill;
    states naming the same file share its Skill).

    Raises:
        InvalidParameterError: a state whose skill is not given, a state or transition the template refuses.
    """
    if not isinstance(spec, TemplateSpec):
        raise InvalidParameterError(f"spec must be a TemplateSpec, got {type(spec).__name__}")
    missing = sorted({state.skill for state in spec.states} - set(skills))
    if missing:
        raise InvalidParameterError(f"no skill given for the skill file(s) {missing} the states name")
    _check_spec(spec)
    try:
        return _build(spec, skills, "template")
    except InvalidFileError as error:
        raise InvalidParameterError(str(error)) from None


def _check_spec(spec: TemplateSpec) -> None:
    """A spec made in Python holds what a file may: its mappings' numbers and its guards (nesting checked
    without recursion) within the file's bounds. InvalidParameterError names the state and the problem."""
    for state in spec.states:
        at = f"template: state {state.name!r:.60}"
        try:
            check_mapping(at, state.mapping)
            for number, transition in enumerate(state.transitions):
                check_guard(f"{at} transitions[{number}]", transition.guard)
        except InvalidFileError as error:
            raise InvalidParameterError(str(error)) from None


def _build(spec: TemplateSpec, files: Mapping[str, Skill], where: str) -> SharedControlTemplate:
    """The template of ``spec`` on the skills ``files`` (by skill file name); InvalidFileError names the
    state (or the template) in ``where`` and the problem."""
    states: list[TemplateState] = []
    for state in spec.states:
        at = f"{where}: state {state.name!r}"
        skill = files[state.skill]
        try:
            transitions = [
                Transition(t.target, _guard(t.guard, skill), t.description) for t in state.transitions
            ]
            states.append(
                TemplateState(
                    state.name,
                    skill,
                    _mapping(state.mapping, at),
                    transitions,
                    gripper=state.gripper,  # type: ignore[arg-type]
                    back=state.back,
                    holds=state.holds,
                    user_gripper=state.user_gripper,
                )
            )
        except InvalidFileError:
            raise
        except SctqpError as error:
            raise _fail(at, str(error)) from None
    try:
        return SharedControlTemplate(states, spec.initial)
    except SctqpError as error:
        raise _fail(where, str(error)) from None


def load_template(path: str | os.PathLike[str]) -> LoadedTemplate:
    """Read a template file and its skill files; build the :class:`SharedControlTemplate`.

    Raises:
        InvalidFileError: one line naming the file (the template, or the state and its skill file) and the
            problem: missing, too large, not UTF-8 TOML, another format or version, unknown keys, bad values,
            a state or transition the template refuses, a skill file that cannot be read.
    """
    target = checked_path(path)
    where, size = check_readable_file(target, "a TOML template")
    if size > MAX_TEMPLATE_BYTES:
        raise _fail(where, f"{size} bytes, more than the {MAX_TEMPLATE_BYTES} bytes a template may have")
    head = read_head(target, where, 4)
    if head.startswith(b"PK"):
        raise _fail(where, "is a zip archive (a skill .npz?), not a TOML template")
    try:
        text = target.read_bytes().decode("utf-8").removeprefix("\ufeff")  # a byte-order mark is skipped
    except UnicodeDecodeError as error:
        raise _fail(where, f"not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise _fail(where, f"cannot be read ({error.strerror})") from None
    check_nesting(where, text)
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise _fail(where, f"not valid TOML ({error})") from None
    except RecursionError:  # not reached after _check_nesting; kept so that no other error escapes
        raise _fail(where, "nested too deeply for the TOML parser") from None
    spec = _parse(document, where)
    files: dict[str, Skill] = {}
    for state in spec.states:
        if state.skill not in files:
            try:
                files[state.skill] = load_skill(target.parent / state.skill)
            except InvalidFileError as error:
                raise _fail(f"{where}: state {state.name!r}", f"skill file: {error}") from None
    template = _build(spec, files, where)
    skills = {state.name: files[state.skill] for state in spec.states}
    return LoadedTemplate(template, skills, spec, target)
