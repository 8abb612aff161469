"""models/panda: the MJCF files themselves (MuJoCo only), in the spirit of Menagerie's model tests."""

from __future__ import annotations

import importlib.metadata
import os
import subprocess
import sys

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco

from sctqp.robot import find_model_file

PANDA_XML = find_model_file("panda/panda.xml")
SCENE_XML = find_model_file("panda/scene.xml")


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(SCENE_XML))


def _step_under_noise(model: mujoco.MjModel, seconds: float, seed: int) -> mujoco.MjData:
    """Reset to home and step with uniform random controls over each actuator's range, new every 10 ms."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    rng = np.random.default_rng(seed)
    low, high = model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()
    unlimited = ~model.actuator_ctrllimited.astype(bool)
    low[unlimited], high[unlimited] = -2.0, 2.0
    n_steps = round(seconds / model.opt.timestep)
    for start in range(0, n_steps, 10):
        data.ctrl[:] = rng.uniform(low, high)
        mujoco.mj_step(model, data, nstep=min(10, n_steps - start))
    return data


@pytest.mark.parametrize("path", [PANDA_XML, SCENE_XML], ids=["panda", "scene"])
def test_model_compiles_with_the_required_options(path) -> None:
    model = mujoco.MjModel.from_xml_path(str(path))
    assert model.opt.timestep == 0.001
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.site("ee_site").id >= 0 and model.key("home").id >= 0
    assert model.nu == 15  # 7 servos, 7 velocity feed-forwards, 1 gripper


@pytest.mark.parametrize("path", [PANDA_XML, SCENE_XML], ids=["panda", "scene"])
def test_model_steps_under_control_noise_without_warnings(path) -> None:
    model = mujoco.MjModel.from_xml_path(str(path))
    data = _step_under_noise(model, seconds=2.0, seed=7)
    assert [w.number for w in data.warning] == [0] * len(data.warning)
    assert data.time == pytest.approx(2.0)  # MuJoCo resets the time too when it resets a diverged state
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))


def test_arm_bodies_are_gravity_compensated_and_joints_have_armature(scene) -> None:
    for i in range(1, 8):
        assert scene.body_gravcomp[scene.body(f"panda_link{i}").id] == 1.0
        joint = scene.joint(f"panda_joint{i}")
        assert scene.dof_armature[joint.dofadr[0]] > 0 and scene.dof_damping[joint.dofadr[0]] > 0
    assert scene.body_gravcomp[scene.body("panda_hand").id] == 1.0


def test_home_keyframe_points_the_hand_down_at_the_workspace(scene) -> None:
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    mujoco.mj_forward(scene, data)
    np.testing.assert_allclose(data.site("ee_site").xpos, [0.35, 0.0, 0.5], atol=1e-3)
    z_axis = data.site("ee_site").xmat.reshape(3, 3)[:, 2]
    assert z_axis @ np.array([0.0, 0.0, -1.0]) > 0.9999
    # The servo targets start at the arm's position, so the robot holds there.
    np.testing.assert_allclose(data.act, data.qpos[:7])
    # The TCP sits between the fingertips: 0.1034 m from the hand along its z axis.
    hand = data.body("panda_hand")
    np.testing.assert_allclose(
        data.site("ee_site").xpos, hand.xpos + 0.1034 * hand.xmat.reshape(3, 3)[:, 2], atol=1e-12
    )


def test_table_top_is_the_plane_z0_and_reaches_past_the_bottle(scene) -> None:
    data = mujoco.MjData(scene)
    mujoco.mj_forward(scene, data)
    top = scene.geom("table_top")
    centre, half = data.geom("table_top").xpos, top.size
    assert centre[2] + half[2] == pytest.approx(0.0, abs=1e-12)
    assert centre[0] + half[0] >= 0.9 and centre[0] - half[0] < 0.0  # under the robot base and the bottle
    np.testing.assert_allclose(data.body("panda_link0").xpos, 0.0)


def test_bottle_stands_on_the_table_where_expected(scene) -> None:
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    radius, half_height = scene.geom("bottle").size[:2]
    assert radius == pytest.approx(0.035) and 2 * half_height == pytest.approx(0.2)
    assert scene.jnt_type[scene.body("bottle").jntadr[0]] == mujoco.mjtJoint.mjJNT_FREE
    mujoco.mj_step(scene, data, nstep=500)
    position = data.body("bottle").xpos
    # Resting on the table top (no sinking through, no toppling), base at (0.6, 0, 0).
    np.testing.assert_allclose(position, [0.6, 0.0, 0.1], atol=2e-3)
    assert data.body("bottle").xmat.reshape(3, 3)[2, 2] > 0.999


def test_fingers_close_on_the_gripper_command(scene) -> None:
    data = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, data, scene.key("home").id)
    data.ctrl[scene.actuator("gripper").id] = 0.01
    mujoco.mj_step(scene, data, nstep=1000)
    fingers = [data.joint(f"panda_finger_joint{i}").qpos[0] for i in (1, 2)]
    np.testing.assert_allclose(fingers, 0.01, atol=1e-3)


def test_committed_mjcf_matches_its_derivation_from_the_urdf() -> None:
    try:
        version = importlib.metadata.version("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data is not installed")
    if f"example-robot-data {version} panda.urdf" not in PANDA_XML.read_text():
        pytest.skip(
            f"panda.xml was derived from another example-robot-data version than the installed {version}"
        )
    script = PANDA_XML.parent / "derive_from_urdf.py"
    result = subprocess.run(
        [sys.executable, str(script), "--check"], capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_license_and_meshes_ship_with_the_model() -> None:
    folder = PANDA_XML.parent
    assert "Apache License" in (folder / "LICENSE").read_text()
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    assert model.nmesh == 10
    for i in range(model.nmesh):
        assert (folder / "meshes" / f"{model.mesh(i).name}.stl").is_file()
