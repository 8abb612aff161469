"""Write jaco2.xml (MJCF) from example-robot-data's Kinova JACO2 URDF (kinova_description/robots/kinova.urdf).

Usage: ``python models/jaco2/derive_from_urdf.py`` writes the file; ``--check`` exits 1 if the committed file
differs from what would be written. What is taken from the URDF and what is ours: see README.md.
"""

from __future__ import annotations

import argparse
import importlib.metadata
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin

HERE = Path(__file__).resolve().parent
OUTPUT = HERE / "jaco2.xml"
URDF_RELATIVE = "example-robot-data/robots/kinova_description/robots/kinova.urdf"
PREFIX = "j2s6s200_"
ARM_LINKS = [f"{PREFIX}link_{i}" for i in range(1, 7)]
ARM_JOINTS = [f"{PREFIX}joint_{i}" for i in range(1, 7)]

# ours: joint armature and damping, servo stiffness, collision capsule radii (m), finger range (rad)
ARMATURE = 0.05  # kg m^2 (reflected rotor inertia order of magnitude for a 160:1 harmonic drive)
DAMPING = 1.0  # N m s/rad
SERVO_KP = {1: 1500.0, 2: 3000.0, 3: 1500.0, 4: 500.0, 5: 500.0, 6: 500.0}  # N m/rad
DAMPER_KV = {1: 150.0, 2: 300.0, 3: 150.0, 4: 50.0, 5: 50.0, 6: 50.0}  # N m s/rad
CAPSULE_RADIUS = {"link_base": 0.045, "link_1": 0.045, "link_2": 0.04, "link_3": 0.035, "link_4": 0.03,
                  "link_5": 0.03, "link_6": 0.04}  # fmt: skip
HAND_LENGTH = 0.09  # m, hand capsule along link 6's -z axis, ending before the finger bases
FINGER_RANGE = (0.0, 1.3)  # rad: 0 open, 1.3 closed (the URDF's finger limit is 1.51)
FINGER_RADIUS = 0.01
# grasp_site: the point held between the finger tips on a 7 cm bottle, GRASP_DEPTH m beyond the end effector
# along the hand's axis (link 6's -z), with the end effector's orientation
GRASP_DEPTH = 0.01
# the finger tip segments bent inward about the finger axis (rad; the URDF's tips continue straight): the
# closing fingers then hold a 7 cm bottle along the tips instead of pinching its rim
TIP_BEND = 0.3
# home: hand pointing down (the end-effector x axis along -z), the end effector at (0.40, 0, 0.45) m (solved
# once with a 6-D damped least-squares IK, rounded to 1e-4 rad)
HOME = (-1.5463, 3.366, 1.9194, 3.1416, 1.4466, 0.0245)


def fmt(value: float) -> str:
    """Shortest round-trip text of a float (integers without a trailing .0)."""
    value = float(value)
    if value == 0.0:
        return "0"
    text = repr(value)
    return text[:-2] if text.endswith(".0") else text


def vec(values: np.ndarray | list[float] | tuple[float, ...]) -> str:
    return " ".join(fmt(v) for v in values)


def rpy_to_quat(rpy: list[float]) -> np.ndarray:
    """(w, x, y, z) of the URDF rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    quaternion = pin.Quaternion(pin.rpy.rpyToMatrix(*rpy))
    return np.array([quaternion.w, quaternion.x, quaternion.y, quaternion.z])


def matrix_to_quat(rotation: np.ndarray) -> np.ndarray:
    quaternion = pin.Quaternion(rotation)
    return np.array([quaternion.w, quaternion.x, quaternion.y, quaternion.z])


def bent(quat: np.ndarray) -> np.ndarray:
    """``quat`` (w, x, y, z) followed by the rotation TIP_BEND about the local z axis (the finger axis)."""
    bend = pin.Quaternion(np.cos(TIP_BEND / 2), 0.0, 0.0, np.sin(TIP_BEND / 2))
    rotated = pin.Quaternion(quat[0], quat[1], quat[2], quat[3]) * bend
    return np.array([rotated.w, rotated.x, rotated.y, rotated.z])


def floats(text: str | None, default: str = "0 0 0") -> list[float]:
    return [float(v) for v in (text if text is not None else default).split()]


def example_robot_data_urdf() -> tuple[Path, str]:
    distribution = importlib.metadata.distribution("example-robot-data")
    share = Path(str(distribution.locate_file("cmeel.prefix/share")))
    return share / URDF_RELATIVE, distribution.version


class Urdf:
    def __init__(self, path: Path) -> None:
        self.root = ET.parse(path).getroot()
        self.joints = {j.get("name"): j for j in self.root.findall("joint")}
        self.links = {link.get("name"): link for link in self.root.findall("link")}

    def origin(self, joint: str) -> tuple[list[float], list[float]]:
        element = self.joints[joint].find("origin")
        return floats(element.get("xyz")), floats(element.get("rpy"))

    def joint_type(self, joint: str) -> str:
        return self.joints[joint].get("type")

    def limit(self, joint: str) -> dict[str, float]:
        return {key: float(value) for key, value in self.joints[joint].find("limit").attrib.items()}

    def axis(self, joint: str) -> list[float]:
        return floats(self.joints[joint].find("axis").get("xyz"))

    def inertial(self, link: str, frame: pin.SE3 | None = None) -> dict[str, str]:
        """MJCF inertial attributes of a URDF link (its inertia rotated into the link frame, then expressed
        in ``frame``'s parent when given)."""
        inertial = self.links[link].find("inertial")
        origin = inertial.find("origin")
        xyz = floats(origin.get("xyz") if origin is not None else None)
        rpy = floats(origin.get("rpy") if origin is not None else None)
        i = {key: float(value) for key, value in inertial.find("inertia").attrib.items()}
        tensor = np.array(
            [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
        )
        rotation = pin.rpy.rpyToMatrix(*rpy)
        if frame is not None:
            rotation = frame.rotation @ rotation
            xyz = list(frame.rotation @ np.array(xyz) + frame.translation)
        tensor = rotation @ tensor @ rotation.T
        full = [tensor[0, 0], tensor[1, 1], tensor[2, 2], tensor[0, 1], tensor[0, 2], tensor[1, 2]]
        mass = float(inertial.find("mass").get("value"))
        return {"pos": vec(xyz), "mass": fmt(mass), "fullinertia": vec(full)}


def sub(parent: ET.Element, tag: str, **attrib: str) -> ET.Element:
    return ET.SubElement(parent, tag, attrib)


def capsule(body: ET.Element, end: list[float], radius: float) -> None:
    """A collision capsule from the body origin to ``end`` (m, body frame)."""
    geom = ET.SubElement(body, "geom")
    geom.set("class", "collision")
    geom.set("type", "capsule")
    geom.set("fromto", vec([0.0, 0.0, 0.0, *end]))
    geom.set("size", fmt(radius))


def build(urdf: Urdf, source_version: str) -> ET.Element:
    mujoco = ET.Element("mujoco", model="jaco2")
    mujoco.append(
        ET.Comment(f" Generated by derive_from_urdf.py from example-robot-data {source_version} kinova.urdf ")
    )
    sub(mujoco, "compiler", angle="radian", autolimits="true")
    sub(mujoco, "option", timestep="0.001", integrator="implicitfast")
    custom = sub(mujoco, "custom")
    for joint in ARM_JOINTS:
        sub(custom, "numeric", name=f"velocity_limit/{joint}", data=fmt(urdf.limit(joint)["velocity"]))
    default = sub(sub(mujoco, "default"), "default")
    default.set("class", "jaco2")
    sub(default, "joint", armature=fmt(ARMATURE), damping=fmt(DAMPING))
    collision = sub(default, "default")
    collision.set("class", "collision")
    sub(collision, "geom", contype="2", conaffinity="1", condim="4", friction="1 0.005 0.0001",
        rgba="0.3 0.3 0.3 1")  # fmt: skip
    finger_class = sub(default, "default")
    finger_class.set("class", "finger")
    sub(finger_class, "joint", armature="0.001", damping="0.05", range=vec(FINGER_RANGE))

    worldbody = sub(mujoco, "worldbody")
    # base -> link_base is a fixed joint (a rotation about z). pinocchio's MJCF parser drops the orientation
    # of a root body without joint, so the root body is unrotated and the mount is folded into link 1's pose
    mount = f"jaco_mounting_block_to_{PREFIX}link_base"
    mount_xyz, mount_rpy = urdf.origin(mount)
    mount_pose = pin.SE3(pin.rpy.rpyToMatrix(*mount_rpy), np.array(mount_xyz))
    body = sub(worldbody, "body", name=f"{PREFIX}link_base", childclass="jaco2")
    sub(body, "inertial", **urdf.inertial(f"{PREFIX}link_base", mount_pose))
    first = pin.SE3(
        pin.rpy.rpyToMatrix(*urdf.origin(ARM_JOINTS[0])[1]), np.array(urdf.origin(ARM_JOINTS[0])[0])
    )
    first = mount_pose * first
    capsule(body, list(first.translation), CAPSULE_RADIUS["link_base"])
    for k, (link, joint) in enumerate(zip(ARM_LINKS, ARM_JOINTS, strict=True)):
        xyz, rpy = urdf.origin(joint)
        quat = rpy_to_quat(rpy)
        if k == 0:
            xyz, quat = list(first.translation), matrix_to_quat(first.rotation)
        body = sub(body, "body", name=link, pos=vec(xyz), quat=vec(quat), gravcomp="1")
        sub(body, "inertial", **urdf.inertial(link))
        attributes = {"name": joint, "axis": vec(urdf.axis(joint))}
        limit = urdf.limit(joint)
        if urdf.joint_type(joint) == "revolute":
            attributes["range"] = vec([limit["lower"], limit["upper"]])
        # continuous: a hinge without range (unlimited)
        attributes["actuatorfrcrange"] = vec([-limit["effort"], limit["effort"]])
        sub(body, "joint", **attributes)
        if k + 1 < len(ARM_JOINTS):
            capsule(body, urdf.origin(ARM_JOINTS[k + 1])[0], CAPSULE_RADIUS[link.removeprefix(PREFIX)])
    capsule(body, [0.0, 0.0, -HAND_LENGTH], CAPSULE_RADIUS["link_6"])
    xyz, rpy = urdf.origin(f"{PREFIX}joint_end_effector")
    sub(body, "site", name="ee_site", pos=vec(xyz), quat=vec(rpy_to_quat(rpy)), size="0.005",
        rgba="1 0.2 0.2 1", group="4")  # fmt: skip
    sub(body, "site", name="grasp_site", pos=vec([xyz[0], xyz[1], xyz[2] - GRASP_DEPTH]),
        quat=vec(rpy_to_quat(rpy)), size="0.005", rgba="0.2 1 0.2 1", group="4")  # fmt: skip
    for finger in (1, 2):
        joint = f"{PREFIX}joint_finger_{finger}"
        link = f"{PREFIX}link_finger_{finger}"
        xyz, rpy = urdf.origin(joint)
        finger_body = sub(body, "body", name=link, pos=vec(xyz), quat=vec(rpy_to_quat(rpy)), gravcomp="1")
        sub(finger_body, "inertial", **urdf.inertial(link))
        finger_joint = sub(finger_body, "joint", name=joint, axis=vec(urdf.axis(joint)))
        finger_joint.set("class", "finger")
        tip_joint = f"{PREFIX}joint_finger_tip_{finger}"
        tip_xyz, tip_rpy = urdf.origin(tip_joint)
        capsule(finger_body, tip_xyz, FINGER_RADIUS)
        tip = f"{PREFIX}link_finger_tip_{finger}"
        tip_body = sub(finger_body, "body", name=tip, pos=vec(tip_xyz), quat=vec(bent(rpy_to_quat(tip_rpy))),
                       gravcomp="1")  # fmt: skip
        sub(tip_body, "inertial", **urdf.inertial(tip))
        capsule(tip_body, [0.044, 0.0, 0.0], FINGER_RADIUS * 0.9)
        sub(tip_body, "site", name=f"{PREFIX}finger_tip_{finger}", pos=vec([0.044, 0.0, 0.0]), size="0.004",
            group="4")  # fmt: skip

    tendon = sub(sub(mujoco, "tendon"), "fixed", name="gripper_split")
    for finger in (1, 2):  # length = minus the mean finger angle: high (0) is open, low is closed
        sub(tendon, "joint", joint=f"{PREFIX}joint_finger_{finger}", coef="-0.5")
    sub(sub(mujoco, "equality"), "joint", joint1=f"{PREFIX}joint_finger_1", joint2=f"{PREFIX}joint_finger_2",
        solimp="0.95 0.99 0.001", solref="0.005 1")  # fmt: skip
    actuator = sub(mujoco, "actuator")
    for k, joint in enumerate(ARM_JOINTS, start=1):
        limit = urdf.limit(joint)
        servo = {
            "name": f"{joint}_servo", "joint": joint, "dyntype": "integrator", "gaintype": "fixed",
            "biastype": "affine", "gainprm": fmt(SERVO_KP[k]), "biasprm": f"0 -{fmt(SERVO_KP[k])} 0",
            "actearly": "true", "ctrlrange": vec([-limit["velocity"], limit["velocity"]]),
        }  # fmt: skip
        if urdf.joint_type(joint) == "revolute":
            servo["actrange"] = vec([limit["lower"], limit["upper"]])
        sub(actuator, "general", **servo)
    for k, joint in enumerate(ARM_JOINTS, start=1):
        sub(actuator, "velocity", name=f"{joint}_damper", joint=joint, kv=fmt(DAMPER_KV[k]))
    sub(actuator, "position", name="gripper", tendon="gripper_split", kp="20", kv="1",
        ctrlrange=vec([-FINGER_RANGE[1], -FINGER_RANGE[0]]), forcerange="-5 5")  # fmt: skip
    n_act = len(ARM_JOINTS)
    qpos = [*HOME, 0.0, 0.0]
    ctrl = [0.0] * (2 * n_act) + [-FINGER_RANGE[0]]
    sub(sub(mujoco, "keyframe"), "key", name="home", qpos=vec(qpos), ctrl=vec(ctrl), act=vec(HOME))
    return mujoco


def render(mujoco: ET.Element) -> str:
    ET.indent(mujoco, space="  ")
    return ET.tostring(mujoco, encoding="unicode") + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--check", action="store_true", help="compare with the committed jaco2.xml")
    args = parser.parse_args()
    path, version = example_robot_data_urdf()
    text = render(build(Urdf(path), version))
    if args.check:
        same = OUTPUT.is_file() and OUTPUT.read_text() == text
        print("jaco2.xml is up to date" if same else "jaco2.xml differs from the derivation")
        return 0 if same else 1
    OUTPUT.write_text(text)
    print(f"wrote {OUTPUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
