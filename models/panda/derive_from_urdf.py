"""Derive models/panda/panda.xml (MJCF) from the Franka Panda URDF shipped in the example-robot-data wheel.

Usage (from the repository root, in an environment where example-robot-data is installed):

    python models/panda/derive_from_urdf.py            # rewrite panda.xml and copy the meshes
    python models/panda/derive_from_urdf.py --check    # exit 1 if panda.xml differs from the derivation

What is taken from the URDF, unchanged: the kinematic tree (joint origins, axes), joint position and velocity
limits, effort limits, link masses, centres of mass and inertia tensors, the collision STL meshes and the
finger collision boxes. What is ours (constants below): joint armature and damping, the actuators, colours,
the ``ee_site`` at the TCP (``panda_hand_tcp``: 0.1034 m along the hand's z axis, the fingertip centre),
gravity compensation on every moving body and the ``home`` keyframe. The massless ``panda_link8`` is merged
into the hand.

Actuation (one pair per arm joint, both fed the commanded joint velocity v in rad/s):
  * ``<joint>_servo``: a position servo whose target is an activation the simulation integrates from ctrl = v
    (dyntype integrator, actearly, actrange = the joint range): force = kp (q_ref - q);
  * ``<joint>_damper``: a velocity actuator, force = kv (ctrl - qdot), fed ctrl = v (kv + damping) / kv so
    that it also cancels the joint's own damping at constant speed.
Together: force = kp (q_ref - q) + kv (v - qdot), a PD servo with velocity feed-forward: no steady lag at
constant speed, no drift at zero command, and the stiff kv term is integrated implicitly (implicitfast).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import math
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
FINGER_JOINTS = ["panda_finger_joint1", "panda_finger_joint2"]
MESHES = ["link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "finger"]

# Our modelling choices (not in the URDF).
ARMATURE = 0.1  # kg m^2, reflected rotor inertia of each arm joint
DAMPING = 1.0  # N m s / rad, arm joint viscous damping
FINGER_ARMATURE = 0.01  # kg
FINGER_DAMPING = 5.0  # N s / m
SERVO_KP = {"big": 4500.0, "small": 2000.0}  # N m / rad; joints 1-4 are "big" (87 N m), 5-7 "small" (12 N m)
SERVO_KV = {"big": 400.0, "small": 100.0}  # N m s / rad
GRIPPER_KP = 1000.0  # N / m
GRIPPER_KV = 30.0  # N s / m
GRIPPER_FORCE = 70.0  # N, the Franka Hand's continuous grasp force
TCP_OFFSET = 0.1034  # m, panda_hand_tcp along the hand's z axis (from the URDF)
HOME_Q = [0.0, -0.6432, 0.0, -2.2334, 0.0, 1.5901, 0.7854]  # rad: hand pointing down at about (0.35, 0, 0.5)
HOME_FINGER = 0.04  # m, gripper open
COLOURS = {"white": "1 1 1 1", "dark": "0.25 0.25 0.25 1", "off_white": "0.9 0.9 0.9 1"}
LINK_COLOUR = {
    "link0": "white",
    "link1": "white",
    "link2": "white",
    "link3": "white",
    "link4": "white",
    "link5": "white",
    "link6": "white",
    "link7": "dark",
    "hand": "off_white",
    "finger": "dark",
}


def fmt(value: float) -> str:
    """Shortest decimal text that round-trips a float64 (exact transfer of the URDF numbers)."""
    if value == 0.0:
        return "0"
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def vec(values: np.ndarray | list[float]) -> str:
    return " ".join(fmt(v) for v in values)


def rpy_to_quat(rpy: list[float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) to a MuJoCo quaternion (w, x, y, z)."""
    r, p, y = (0.5 * a for a in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def floats(text: str | None, default: str = "0 0 0") -> list[float]:
    return [float(v) for v in (text or default).split()]


def example_robot_data_panda() -> Path:
    """Folder panda_description inside the installed example-robot-data wheel."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        sys.exit("example-robot-data is not installed: pip install example-robot-data")
    folder = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots/panda_description")))
    if not folder.is_dir():
        sys.exit(f"panda_description not found in the example-robot-data wheel (looked in {folder})")
    return folder


class Urdf:
    """The few URDF facts the MJCF needs, by link and joint name."""

    def __init__(self, path: Path):
        root = ET.parse(path).getroot()
        self.links = {link.get("name"): link for link in root.findall("link")}
        self.joints = {joint.get("name"): joint for joint in root.findall("joint")}

    def origin(self, joint: str) -> tuple[list[float], list[float]]:
        element = self.joints[joint].find("origin")
        if element is None:
            return [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        return floats(element.get("xyz")), floats(element.get("rpy"))

    def limit(self, joint: str) -> dict[str, float]:
        element = self.joints[joint].find("limit")
        return {key: float(element.get(key)) for key in ("lower", "upper", "velocity", "effort")}

    def axis(self, joint: str) -> list[float]:
        return floats(self.joints[joint].find("axis").get("xyz"), "1 0 0")

    def inertial(self, link: str) -> ET.Element:
        inertial = self.links[link].find("inertial")
        xyz, rpy = floats(inertial.find("origin").get("xyz")), floats(inertial.find("origin").get("rpy"))
        if any(rpy):
            raise ValueError(f"{link}: rotated inertial frames are not handled")
        mass = float(inertial.find("mass").get("value"))
        i = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        full = [i["ixx"], i["iyy"], i["izz"], i["ixy"], i["ixz"], i["iyz"]]
        return ET.Element("inertial", pos=vec(xyz), mass=fmt(mass), fullinertia=vec(full))

    def finger_boxes(self, link: str) -> list[tuple[list[float], list[float], list[float]]]:
        boxes = []
        for collision in self.links[link].findall("collision"):
            box = collision.find("geometry/box")
            if box is None:
                continue
            origin = collision.find("origin")
            boxes.append((floats(origin.get("xyz")), floats(origin.get("rpy")), floats(box.get("size"))))
        return boxes


def sub(parent: ET.Element, tag: str, **attrib: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k.rstrip("_"): v for k, v in attrib.items()})


def build(urdf: Urdf, source_version: str) -> ET.Element:
    mujoco = ET.Element("mujoco", model="panda")
    mujoco.append(
        ET.Comment(f" Generated by derive_from_urdf.py from example-robot-data {source_version} panda.urdf ")
    )
    sub(mujoco, "compiler", angle="radian", meshdir="meshes", autolimits="true")
    sub(mujoco, "option", timestep="0.001", integrator="implicitfast")

    custom = sub(mujoco, "custom")
    for joint in ARM_JOINTS + FINGER_JOINTS:
        sub(custom, "numeric", name=f"velocity_limit/{joint}", data=fmt(urdf.limit(joint)["velocity"]))

    default = sub(sub(mujoco, "default"), "default", class_="panda")
    sub(default, "joint", armature=fmt(ARMATURE), damping=fmt(DAMPING))
    sub(
        sub(default, "default", class_="visual"), "geom", type="mesh", contype="0", conaffinity="0", group="2"
    )
    # Robot geoms collide with the environment (contype 1 objects) but not with each other.
    sub(
        sub(default, "default", class_="collision"),
        "geom",
        group="3",
        contype="2",
        conaffinity="1",
        condim="4",
        friction="1 0.005 0.0001",
        rgba="0.5 0.5 0.5 1",
    )
    sub(
        sub(default, "default", class_="finger"),
        "joint",
        type="slide",
        armature=fmt(FINGER_ARMATURE),
        damping=fmt(FINGER_DAMPING),
    )

    asset = sub(mujoco, "asset")
    for name, rgba in COLOURS.items():
        sub(asset, "material", name=name, rgba=rgba, specular="0.3", shininess="0.4")
    for mesh in MESHES:
        sub(asset, "mesh", name=mesh, file=f"{mesh}.stl")

    worldbody = sub(mujoco, "worldbody")
    body = sub(worldbody, "body", name="panda_link0", childclass="panda")
    body.append(urdf.inertial("panda_link0"))
    add_link_geoms(body, "link0")

    parent = body
    for index, joint in enumerate(ARM_JOINTS, start=1):
        xyz, rpy = urdf.origin(joint)
        link = f"panda_link{index}"
        attrib = {"name": link, "pos": vec(xyz)}
        if any(rpy):
            attrib["quat"] = vec(rpy_to_quat(rpy))
        attrib["gravcomp"] = "1"
        child = ET.SubElement(parent, "body", attrib)
        child.append(urdf.inertial(link))
        limit = urdf.limit(joint)
        sub(
            child,
            "joint",
            name=joint,
            axis=vec(urdf.axis(joint)),
            range=f"{fmt(limit['lower'])} {fmt(limit['upper'])}",
            actuatorfrcrange=f"{fmt(-limit['effort'])} {fmt(limit['effort'])}",
        )
        add_link_geoms(child, f"link{index}")
        parent = child

    # panda_link8 (massless, 0.107 m along z) and panda_hand_joint (yaw -pi/4) merged into one body.
    xyz8, rpy8 = urdf.origin("panda_joint8")
    _, rpy_hand = urdf.origin("panda_hand_joint")
    if any(rpy8) or any(urdf.origin("panda_hand_joint")[0]):
        raise ValueError("unexpected panda_link8 / panda_hand_joint origin")
    hand = sub(
        parent, "body", name="panda_hand", pos=vec(xyz8), quat=vec(rpy_to_quat(rpy_hand)), gravcomp="1"
    )
    hand.append(urdf.inertial("panda_hand"))
    add_link_geoms(hand, "hand")
    tcp_xyz, tcp_rpy = urdf.origin("panda_hand_tcp_joint")
    if abs(tcp_xyz[2] - TCP_OFFSET) > 1e-12 or any(tcp_rpy):
        raise ValueError("unexpected panda_hand_tcp origin")
    sub(hand, "site", name="ee_site", pos=vec(tcp_xyz), size="0.005", rgba="1 0.2 0.2 1", group="4")

    for joint, link, sign in zip(
        FINGER_JOINTS, ["panda_leftfinger", "panda_rightfinger"], [1, -1], strict=True
    ):
        xyz, _ = urdf.origin(joint)
        finger = sub(hand, "body", name=link, pos=vec(xyz), gravcomp="1")
        finger.append(urdf.inertial(link))
        limit = urdf.limit(joint)
        sub(
            finger,
            "joint",
            name=joint,
            class_="finger",
            axis=vec(urdf.axis(joint)),
            range=f"{fmt(limit['lower'])} {fmt(limit['upper'])}",
        )
        geom = sub(finger, "geom", class_="visual", mesh="finger", material=LINK_COLOUR["finger"])
        if sign < 0:
            geom.set("quat", "0 0 0 1")  # the right finger's mesh is the left one turned by pi about z
        for box_xyz, box_rpy, size in urdf.finger_boxes(link):
            box = sub(
                finger,
                "geom",
                class_="collision",
                type="box",
                pos=vec(box_xyz),
                size=vec([0.5 * s for s in size]),
            )
            if any(box_rpy):
                box.set("quat", vec(rpy_to_quat(box_rpy)))

    tendon = sub(sub(mujoco, "tendon"), "fixed", name="gripper_split")
    for joint in FINGER_JOINTS:
        sub(tendon, "joint", joint=joint, coef="0.5")
    equality = sub(mujoco, "equality")
    sub(
        equality,
        "joint",
        joint1=FINGER_JOINTS[0],
        joint2=FINGER_JOINTS[1],
        solimp="0.95 0.99 0.001",
        solref="0.005 1",
    )

    actuator = sub(mujoco, "actuator")
    for index, joint in enumerate(ARM_JOINTS, start=1):
        size = "big" if index <= 4 else "small"
        limit = urdf.limit(joint)
        kp = SERVO_KP[size]
        sub(
            actuator,
            "general",
            name=f"{joint}_servo",
            joint=joint,
            dyntype="integrator",
            gaintype="fixed",
            biastype="affine",
            gainprm=fmt(kp),
            biasprm=f"0 {fmt(-kp)} 0",
            actearly="true",
            ctrlrange=f"{fmt(-limit['velocity'])} {fmt(limit['velocity'])}",
            actrange=f"{fmt(limit['lower'])} {fmt(limit['upper'])}",
        )
    for index, joint in enumerate(ARM_JOINTS, start=1):
        size = "big" if index <= 4 else "small"
        sub(actuator, "velocity", name=f"{joint}_damper", joint=joint, kv=fmt(SERVO_KV[size]))
    sub(
        actuator,
        "position",
        name="gripper",
        tendon="gripper_split",
        kp=fmt(GRIPPER_KP),
        kv=fmt(GRIPPER_KV),
        ctrlrange="0 0.04",
        forcerange=f"{fmt(-GRIPPER_FORCE)} {fmt(GRIPPER_FORCE)}",
    )

    keyframe = sub(mujoco, "keyframe")
    sub(
        keyframe,
        "key",
        name="home",
        qpos=vec([*HOME_Q, HOME_FINGER, HOME_FINGER]),
        ctrl=vec([0.0] * 14 + [HOME_FINGER]),
        act=vec(HOME_Q),
    )
    return mujoco


def add_link_geoms(body: ET.Element, mesh: str) -> None:
    sub(body, "geom", class_="visual", mesh=mesh, material=LINK_COLOUR[mesh])
    sub(body, "geom", class_="collision", type="mesh", mesh=mesh)


def render(mujoco: ET.Element) -> str:
    ET.indent(mujoco, space="  ")
    return ET.tostring(mujoco, encoding="unicode") + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only compare with the committed panda.xml")
    args = parser.parse_args()
    source = example_robot_data_panda()
    version = importlib.metadata.version("example-robot-data")
    text = render(build(Urdf(source / "urdf" / "panda.urdf"), version))
    target = HERE / "panda.xml"
    if args.check:
        same = target.is_file() and target.read_text() == text
        print("panda.xml is up to date" if same else "panda.xml differs from the derivation")
        return 0 if same else 1
    (HERE / "meshes").mkdir(exist_ok=True)
    for mesh in MESHES:
        shutil.copyfile(source / "meshes" / "collision" / f"{mesh}.stl", HERE / "meshes" / f"{mesh}.stl")
    shutil.copyfile(source / "LICENSE", HERE / "LICENSE")
    target.write_text(text)
    print(f"wrote {target} and {len(MESHES)} meshes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
