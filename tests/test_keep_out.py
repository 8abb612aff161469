"""Keep-out rows for a known box (sctqp.control.BoxKeepOut) through SharedController(extra_blocks=...), in
closed loop on the MuJoCo Panda with a user pushing toward the box (issue 8, point 5)."""

from __future__ import annotations

import numpy as np
import pytest

from sctqp.control import BoxKeepOut, ControllerConfig, LinearVelocityMapping, SharedController
from sctqp.demos import load_example_demonstrations
from sctqp.errors import InvalidParameterError
from sctqp.sim.loop import ClosedLoop
from sctqp.sim.scenarios import build_panda_setup
from sctqp.skills import Skill

HALF = np.array([0.02, 0.02, 0.02])  # a 4 cm box
MARGIN = 0.015


def test_signed_distance_and_validation() -> None:
    box = BoxKeepOut([0.0, 0.0, 0.0], [0.1, 0.2, 0.3], margin=0.05)
    assert box.signed_distance([0.5, 0.0, 0.0]) == pytest.approx(0.35)
    assert box.signed_distance([0.0, 0.0, 0.0]) == pytest.approx(-0.15)
    assert box.signed_distance([0.25, 0.35, 0.0]) == pytest.approx(np.hypot(0.1, 0.1))
    for kwargs, name in [
        ({"center": [0.0, 0.0]}, "center"),
        ({"half_extents": [0.1, 0.0, 0.1]}, "half_extents"),
        ({"margin": -0.01}, "margin"),
        ({"gain": np.nan}, "gain"),
        ({"activation_distance": 0.0}, "activation_distance"),
        ({"standoff": "x"}, "standoff"),
    ]:
        args = {"center": [0.0, 0.0, 0.0], "half_extents": [0.1, 0.1, 0.1], **kwargs}
        with pytest.raises(InvalidParameterError, match=name):
            BoxKeepOut(**args)


@pytest.fixture(scope="module")
def bent_skill() -> tuple[Skill, np.ndarray]:
    """The bundled skill bent 3 cm up around a box that stands on its learned path at s = 0.5."""
    learned = Skill.learn(load_example_demonstrations(), rng=np.random.default_rng(0))
    centre = learned.preview_position(0.5)
    skill = Skill(learned.kmp.copy())
    skill.begin_correction(0.5)
    for _ in range(15):
        skill.correct([0.0, 0.0, 1.0], 0.02)
    skill.end_correction()
    return skill, centre


def _run(skill: Skill, centre: np.ndarray, blocks: list[BoxKeepOut]) -> np.ndarray:
    setup = build_panda_setup(rng=np.random.default_rng(0), skill=skill)
    controller = SharedController(
        setup.robot, skill.cylinder, LinearVelocityMapping(), ControllerConfig(dt=1e-3), extra_blocks=blocks
    )
    loop = ClosedLoop(setup.arm, controller, control_rate=1000.0)

    def toward_the_box(t, observation):  # forward along the skill and straight at the box
        to_box = centre - observation.ee_position
        return 0.7 * np.asarray(observation.tangent) + 0.7 * to_box / np.linalg.norm(to_box)

    rollout = loop.run(toward_the_box, 8.0, q0=setup.q_start)
    assert not setup.arm.data.warning.number.any()
    return rollout.ee_position


@pytest.mark.slow
def test_the_arm_never_enters_the_inflated_box_in_closed_loop(bent_skill) -> None:
    skill, centre = bent_skill
    block = BoxKeepOut(centre, HALF, margin=MARGIN)
    positions = _run(skill, centre, [block])
    distances = np.array([block.signed_distance(p) for p in positions])
    assert distances.min() > 0.0  # measured: 2.0 mm (the standoff)
    assert distances.min() < 0.01  # it was pushed right up to the box
    assert block.closest_distance == pytest.approx(distances.min(), abs=2e-3)
    # without the rows the same user drives into the box: the bent tube alone does not exclude it
    free = _run(skill, centre, [])
    assert min(block.signed_distance(p) for p in free) < -0.02


def _kinematic(panda, cylinder, blocks, user, q, seconds: float) -> tuple[np.ndarray, list]:
    import pinocchio as pin

    controller = SharedController(
        panda, cylinder, LinearVelocityMapping(max_speed=0.15, deadzone=0.0), extra_blocks=blocks
    )
    positions, results = [], []
    for k in range(round(seconds / 1e-3)):
        t = k * 1e-3
        position = panda.kinematics(q)[0]
        result = controller.step(q, user(position), t, t)
        results.append(result)
        positions.append(result.diagnostics.ee_position)
        q = pin.integrate(panda.model, q, result.velocity * 1e-3)
    return np.array(positions), results


@pytest.mark.parametrize("offset", [(0.0, 0.0, -0.05), (0.04, 0.04, -0.04), (-0.045, 0.0, 0.045)])
def test_face_edge_and_corner_approaches_stop_outside(panda, learned_cylinder, offset) -> None:
    """Kinematic loop: a box near the tube (its face, an edge or a corner toward the arm), a user pushing at
    its centre: the end effector stops outside the inflated box, the row is hard (no slack used)."""
    from sctqp.robot.ik import solve_position_ik

    start = learned_cylinder.centers[len(learned_cylinder.centers) // 2]
    centre = start + np.asarray(offset)
    block = BoxKeepOut(centre, [0.01, 0.01, 0.01], margin=0.01)
    q = solve_position_ik(panda, start, panda.q_home)

    def at_the_box(position):
        return (centre - position) / np.linalg.norm(centre - position)

    positions, results = _kinematic(panda, learned_cylinder, [block], at_the_box, q, 1.5)
    distances = np.array([block.signed_distance(p) for p in positions])
    assert distances.min() > 0.0
    assert distances[-1] < block.standoff + 2e-3  # it went right up to the box
    assert all(r.diagnostics.slack <= 1e-9 for r in results)


def test_a_start_inside_the_box_is_pushed_out(panda, learned_cylinder) -> None:
    from sctqp.robot.ik import solve_position_ik

    start = learned_cylinder.centers[len(learned_cylinder.centers) // 2]
    block = BoxKeepOut(start + np.array([0.0, 0.0, 0.005]), [0.02, 0.02, 0.02], margin=0.005)
    q = solve_position_ik(panda, start, panda.q_home)
    positions, _ = _kinematic(panda, learned_cylinder, [block], lambda p: np.zeros(3), q, 1.0)
    distances = np.array([block.signed_distance(p) for p in positions])
    assert distances[0] < 0.0
    assert distances[-1] > distances[0] + 0.01  # it moves out
