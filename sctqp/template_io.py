"""Template files: a :class:`~sctqp.template.SharedControlTemplate` as TOML, its skills as skill files.

Format ``sctqp-template`` version 1::

    format = "sctqp-template"
    format_version = 1
    initial = "approach"

    [[states]]
    name = "approach"
    skill = "my_approach.npz"       # a skill file (sctqp.skill_io), relative to the TOML file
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
state's own skill), ``time_in_state`` (s), ``event`` (a name), ``grasp_holds`` (true or false: the grasp
sensor's verdict), ``visits_at_least`` (``{ state = "release", count = 2 }``), ``all_of`` or ``any_of`` (a
list of guards).
States that name the same skill file share one :class:`~sctqp.skill.Skill`. Reading uses :mod:`tomllib`;
writing uses the small writer here (the subset above).
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import tomllib

from sctqp.control.input_mapping import AngularVelocityMapping, LinearVelocityMapping
from sctqp.demos.fileio import check_readable_file, checked_path, describe_path, open_for_writing, read_head
from sctqp.errors import InvalidFileError, InvalidParameterError, SctqpError
from sctqp.skill import Skill
from sctqp.template import (
    Guard,
    InputMapping,
    SharedControlTemplate,
    TemplateState,
    Transition,
    all_of,
    any_of,
    event,
    grasp_holds,
    near_end,
    phase_reached,
    time_in_state,
    visits_at_least,
)

__all__ = [
    "MAX_TEMPLATE_BYTES",
    "TEMPLATE_FORMAT",
    "TEMPLATE_FORMAT_VERSION",
    "LoadedTemplate",
    "StateSpec",
    "TemplateSpec",
    "TransitionSpec",
    "load_template",
    "pick_template_spec",
    "save_template",
    "template_to_toml",
]

TEMPLATE_FORMAT = "sctqp-template"
"""The ``format`` field of a template file."""
TEMPLATE_FORMAT_VERSION = 1
"""The ``format_version`` this code writes and reads."""
MAX_TEMPLATE_BYTES = 1_000_000
"""Largest template file read (bytes)."""
MAX_GUARD_DEPTH = 16
"""Deepest nesting of all_of / any_of in a guard."""

_GUARD_KEYS = (
    "phase_reached",
    "near_end",
    "time_in_state",
    "event",
    "grasp_holds",
    "visits_at_least",
    "all_of",
    "any_of",
)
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

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _toml_value(value: Any, what: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise InvalidParameterError(f"{what} must be finite to be written, got {value!r}")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # JSON string escapes are valid TOML basic strings
    if isinstance(value, Mapping):
        items = ", ".join(f"{_toml_key(str(k))} = {_toml_value(v, f'{what}.{k}')}" for k, v in value.items())
        return "{ " + items + " }" if items else "{}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, f"{what}[]") for v in value) + "]"
    raise InvalidParameterError(f"{what}: cannot write a {type(value).__name__} to TOML")


def template_to_toml(spec: TemplateSpec) -> str:
    """The TOML text of ``spec`` (format ``sctqp-template`` version 1)."""
    if not isinstance(spec, TemplateSpec):
        raise InvalidParameterError(f"spec must be a TemplateSpec, got {type(spec).__name__}")
    lines = [
        f"format = {_toml_value(TEMPLATE_FORMAT, 'format')}",
        f"format_version = {TEMPLATE_FORMAT_VERSION}",
        f"initial = {_toml_value(spec.initial, 'initial')}",
    ]
    for state in spec.states:
        lines += ["", "[[states]]"]
        lines.append(f"name = {_toml_value(state.name, 'name')}")
        lines.append(f"skill = {_toml_value(state.skill, 'skill')}")
        lines.append(f"mapping = {_toml_value(dict(state.mapping), 'mapping')}")
        if state.gripper is not None:
            lines.append(f"gripper = {_toml_value(state.gripper, 'gripper')}")
        if state.back is not None:
            lines.append(f"back = {_toml_value(state.back, 'back')}")
        lines.append(f"holds = {_toml_value(state.holds, 'holds')}")
        if state.user_gripper:
            lines.append("user_gripper = true")
        for transition in state.transitions:
            lines += ["", "[[states.transitions]]"]
            lines.append(f"target = {_toml_value(transition.target, 'target')}")
            lines.append(f"description = {_toml_value(transition.description, 'description')}")
            lines.append(f"guard = {_toml_value(dict(transition.guard), 'guard')}")
    return "\n".join(lines) + "\n"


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
        skill.save(folder / name)
    with open_for_writing(target, "template TOML", binary=False) as handle:
        handle.write(text)
    return target


# --- reading ------------------------------------------------------------------------------------------------


def _fail(where: str, message: str) -> InvalidFileError:
    return InvalidFileError(f"{where}: {' '.join(message.split())}")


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


def _check_guard(where: str, guard: Any, depth: int = 0) -> None:
    if depth > MAX_GUARD_DEPTH:
        raise _fail(where, f"guard nested deeper than {MAX_GUARD_DEPTH} levels")
    if not (isinstance(guard, Mapping) and len(guard) == 1):
        raise _fail(
            where,
            f"a guard is a table with exactly one of the keys {', '.join(_GUARD_KEYS)}; got {guard!r:.80}",
        )
    ((key, value),) = guard.items()
    if key not in _GUARD_KEYS:
        raise _fail(where, f"unknown guard {key!r}; allowed: {', '.join(_GUARD_KEYS)}")
    if key in ("all_of", "any_of"):
        if not (isinstance(value, list) and value):
            raise _fail(where, f"{key} takes a non-empty list of guards, got {value!r:.60}")
        for inner in value:
            _check_guard(where, inner, depth + 1)
    elif key == "event":
        if not (isinstance(value, str) and value):
            raise _fail(where, f"event takes a non-empty name, got {value!r:.60}")
    elif key == "grasp_holds":
        if not isinstance(value, bool):
            raise _fail(where, f"grasp_holds takes true or false, got {value!r:.60}")
    elif key == "visits_at_least":
        if not (
            isinstance(value, Mapping)
            and set(value) == {"state", "count"}
            and isinstance(value["state"], str)
            and value["state"]
            and isinstance(value["count"], int)
            and not isinstance(value["count"], bool)
            and value["count"] >= 1
        ):
            raise _fail(
                where, f"visits_at_least takes {{ state = name, count = integer >= 1 }}, got {value!r:.60}"
            )
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, f"{key} takes a number, got {value!r:.60}")


def _parse(document: Mapping[str, Any], where: str) -> TemplateSpec:
    """A TemplateSpec from a parsed TOML document (format, version, keys and types checked)."""
    name = document.get("format")
    if name != TEMPLATE_FORMAT:
        raise _fail(where, f"format {name!r:.60}, not a {TEMPLATE_FORMAT!r} file")
    version = document.get("format_version")
    if version != TEMPLATE_FORMAT_VERSION:
        raise _fail(
            where,
            f"{TEMPLATE_FORMAT} format version {version!r:.30}; this sctqp reads {TEMPLATE_FORMAT_VERSION}",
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
        if not (isinstance(mapping, Mapping) and mapping.get("type") in _MAPPINGS):
            raise _fail(at, f"mapping must be a table with type = 'linear' or 'angular', got {mapping!r:.80}")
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
            _check_guard(there, item["guard"])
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
    return TemplateSpec(initial, tuple(states))  # type: ignore[arg-type]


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
        "event": event,
        "grasp_holds": grasp_holds,
    }[key](value)


def _mapping(spec: Mapping[str, Any], where: str) -> InputMapping:
    options = {k: v for k, v in spec.items() if k != "type"}
    try:
        return _MAPPINGS[spec["type"]](**options)
    except TypeError as error:
        raise _fail(where, f"mapping: {error}") from None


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
        text = target.read_bytes().decode("utf-8")
    except UnicodeDecodeError as error:
        raise _fail(where, f"not UTF-8 text ({error.reason} at byte {error.start})") from None
    except OSError as error:
        raise _fail(where, f"cannot be read ({error.strerror})") from None
    try:
        document = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise _fail(where, f"not valid TOML ({error})") from None
    spec = _parse(document, where)
    folder = target.parent
    loaded: dict[str, Skill] = {}
    states: list[TemplateState] = []
    skills: dict[str, Skill] = {}
    for state in spec.states:
        at = f"{where}: state {state.name!r}"
        if state.skill not in loaded:
            try:
                loaded[state.skill] = Skill.load(folder / state.skill)
            except InvalidFileError as error:
                raise _fail(at, f"skill file: {error}") from None
        skill = loaded[state.skill]
        skills[state.name] = skill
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
        template = SharedControlTemplate(states, spec.initial)
    except SctqpError as error:
        raise _fail(where, str(error)) from None
    return LoadedTemplate(template, skills, spec, target)


# --- the bundled pick template ------------------------------------------------------------------------------


def _skill_file(skill: str) -> str:
    return skill + SKILL_FILE_SUFFIX


SKILL_FILE_SUFFIX = ".npz"
"""Suffix of the skill files :func:`pick_template_spec` names."""


def pick_template_spec() -> TemplateSpec:
    """The spec of :func:`sctqp.sim.scenarios.build_pick_states` (robot grasps; the skill files are named
    after the skills: approach, descend, lift and manual (:func:`~sctqp.sim.scenarios.manual_skill`), suffix
    .npz)."""
    from sctqp.sim.scenarios import (
        CLOSE_TIME,
        FALLBACK_TIME,
        FALLBACK_TOLERANCE,
        GOAL_TOLERANCE,
        GRASP_ATTEMPTS,
        OPEN_TIME,
        STATE_TIMEOUT,
    )

    def arrived() -> dict[str, Any]:
        return {
            "any_of": [
                {"all_of": [{"phase_reached": 0.5}, {"near_end": GOAL_TOLERANCE}]},
                {"all_of": [{"time_in_state": FALLBACK_TIME}, {"near_end": FALLBACK_TOLERANCE}]},
            ]
        }

    world = {"type": "linear", "frame": "world"}
    timeout = TransitionSpec(
        "manual", {"time_in_state": float(STATE_TIMEOUT)}, "time-out: the user takes over"
    )
    lost = TransitionSpec("release", {"grasp_holds": False}, "the gripper holds nothing")
    closed = {"time_in_state": float(CLOSE_TIME)}
    opened = {"time_in_state": float(OPEN_TIME)}
    return TemplateSpec(
        "approach",
        (
            StateSpec(
                "approach",
                _skill_file("approach"),
                world,
                (TransitionSpec("descend", arrived(), "above the object"), timeout),
                gripper="open",
            ),
            StateSpec(
                "descend",
                _skill_file("descend"),
                world,
                (
                    TransitionSpec("grasp", arrived(), "fingers around the object"),
                    TransitionSpec("grasp", {"event": "gripper"}, "the user asked to grasp"),
                    timeout,
                ),
                gripper="open",
                back="approach",
            ),
            StateSpec(
                "grasp",
                _skill_file("descend"),
                world,
                (
                    TransitionSpec(
                        "release", {"all_of": [closed, {"grasp_holds": False}]}, "the gripper holds nothing"
                    ),
                    TransitionSpec("lift", closed, "gripper closed"),
                ),
                gripper="close",
                back="descend",
                holds=True,
            ),
            StateSpec(
                "lift",
                _skill_file("lift"),
                world,
                (
                    lost,
                    TransitionSpec("hold", arrived(), "lifted"),
                    TransitionSpec(
                        "hold",
                        {"time_in_state": float(STATE_TIMEOUT)},
                        "time-out with the object held: hold it",
                    ),
                ),
                back="descend",
            ),
            StateSpec("hold", _skill_file("lift"), world, (lost,), back="lift", holds=True),
            StateSpec(
                "release",
                _skill_file("descend"),
                world,
                (
                    TransitionSpec(
                        "manual",
                        {
                            "all_of": [
                                opened,
                                {"visits_at_least": {"state": "release", "count": GRASP_ATTEMPTS}},
                            ]
                        },
                        "grasp failed again: the user takes over",
                    ),
                    TransitionSpec("approach", opened, "retry the grasp"),
                ),
                gripper="open",
                back="approach",
                holds=True,
            ),
            StateSpec("manual", _skill_file("manual"), world, back="approach", user_gripper=True),
        ),
    )
