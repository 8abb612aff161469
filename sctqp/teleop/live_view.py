"""The live meshcat view of a teleoperation session, redrawn at >= 20 Hz from a background thread.

Shown: the robot (with its fingers), the table and bottle, the current state's tube and its directrix, the
original directrix and the deformed one while correcting, the preview point, the command as an arrow from
the hand, and the state, level and status as text (meshcat 0.3.2 has no text geometry: the text is drawn by
PIL into a PNG texture on a thin board). The server is a child process that ends with this one; it listens
on 127.0.0.1 unless another host is asked for (:mod:`sctqp.teleop.local_meshcat_server`).

The control loop only hands over snapshots (:meth:`LiveView.update`, a copy under a lock); the thread does
the kinematics and the zmq round trips, so a slow browser or server delays the view, not the control tick.
"""

from __future__ import annotations

import contextlib
import io
import math
import threading
from dataclasses import dataclass

import numpy as np

from sctqp.teleop.status_line import Snapshot

__all__ = ["BOARD_COLUMNS", "LiveView", "arrow_transforms", "board_lines", "text_png"]

VIEW_RATE = 30.0  # Hz, at most, frames sent to the browser
TUBE_RATE = 5.0  # Hz, at most, while a correction deforms the tube
TEXT_RATE = 4.0  # Hz, at most, text redraws
TEXT_SIZE = (640, 120)  # px
BOARD_SIZE = (0.64, 0.12)  # m
ARROW_LENGTH = 0.15  # m for a full-deflection command
CAMERA_DIRECTION = np.array([1.2, -1.0, 0.8])
BOARD_COLUMNS = 64  # characters of a board line (5 lines on TEXT_SIZE)


def text_png(lines: list[str], size: tuple[int, int] = TEXT_SIZE) -> bytes:
    """``lines`` drawn black on white into a PNG of ``size`` (width, height) px; returns its bytes."""
    from PIL import Image, ImageDraw, ImageFont

    image = Image.new("RGB", size, "white")
    draw = ImageDraw.Draw(image)
    try:
        font = ImageFont.load_default(size=max(10, int(0.8 * (size[1] - 8) / max(len(lines), 1))))
    except TypeError:  # Pillow < 10.1 has one fixed-size default font
        font = ImageFont.load_default()
    step = (size[1] - 8) / max(len(lines), 1)
    for i, line in enumerate(lines):
        draw.text((8, 4 + i * step), line, fill="black", font=font)
    buffer = io.BytesIO()
    image.save(buffer, format="PNG")
    return buffer.getvalue()


def board_lines(snapshot: Snapshot) -> tuple[str, ...]:
    """The board's five lines: the guidance (what to do now, wrapped on two), the last event, the state with
    the gripper and the correction, the controller's numbers; each at most :data:`BOARD_COLUMNS` long."""
    import textwrap

    guidance = textwrap.wrap("> " + (snapshot.guidance or "-"), BOARD_COLUMNS, subsequent_indent="  ")
    if len(guidance) > 2:
        guidance = [guidance[0], textwrap.shorten(" ".join(guidance[1:]), BOARD_COLUMNS, placeholder="...")]
    guidance += [""] * (2 - len(guidance))
    lines = (
        *guidance,
        f"last: {snapshot.message}" if snapshot.message else "",
        f"state {snapshot.state}   gripper {snapshot.gripper}   correction {snapshot.correction}",
        f"phase {snapshot.phase:.2f} level {snapshot.level:.2f} {snapshot.status} "
        f"rtf {snapshot.real_time_factor:.2f} missed {snapshot.missed}"
        + (
            f" at {snapshot.rate:g} of {snapshot.requested_rate:g} Hz"
            if snapshot.rate < snapshot.requested_rate
            else ""
        ),
    )
    return tuple(line if len(line) <= BOARD_COLUMNS else line[: BOARD_COLUMNS - 3] + "..." for line in lines)


def _rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the y axis to the unit vector ``direction``."""
    y = np.array([0.0, 1.0, 0.0])
    d = direction / np.linalg.norm(direction)
    axis = np.cross(y, d)
    sin, cos = float(np.linalg.norm(axis)), float(np.dot(y, d))
    if sin < 1e-12:
        return np.eye(3) if cos > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sin
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + sin * skew + (1.0 - cos) * skew @ skew


def arrow_transforms(origin: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(4, 4) transforms of the unit shaft and head (meshcat cylinders along y, centred) drawing
    ``command`` (3,) as an arrow from ``origin`` (3,) m; None for a zero command."""
    norm = float(np.linalg.norm(command))
    if not (math.isfinite(norm) and norm > 1e-9):
        return None
    length = ARROW_LENGTH * min(norm, 1.0)
    rotation = _rotation_y_to(command)
    head = min(0.03, 0.4 * length)
    shaft = np.eye(4)
    shaft[:3, :3] = rotation @ np.diag([1.0, length - head, 1.0])
    shaft[:3, 3] = origin + rotation @ np.array([0.0, 0.5 * (length - head), 0.0])
    tip = np.eye(4)
    tip[:3, :3] = rotation @ np.diag([1.0, head, 1.0])
    tip[:3, 3] = origin + rotation @ np.array([0.0, length - 0.5 * head, 0.0])
    return shaft, tip


@dataclass
class _Frame:
    snapshot: Snapshot
    q: np.ndarray
    cylinder: object
    cylinder_version: int
    original_directrix: np.ndarray | None
    preview: np.ndarray | None


class LiveView:
    """Serve ``session``'s scene on a local meshcat server and keep it live (see the module docstring).

    Attributes: url: the page to open in a browser. frames_sent: frames drawn so far.
    """

    def __init__(self, session: object, *, host: str = "127.0.0.1") -> None:
        import meshcat
        import meshcat.geometry as geometry
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        from sctqp.robot.resources import find_model_file
        from sctqp.viz.meshcat_scene import SkillScene

        self.session = session
        from sctqp.teleop import local_meshcat_server

        # a child that ends with this process; its page on ``host`` (127.0.0.1 unless asked), zmq on 127.0.0.1
        self._server, zmq_url, self.url = local_meshcat_server.start(host)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints its URL; we print ours
                self.visualizer = meshcat.Visualizer(zmq_url=zmq_url)
        except BaseException:
            self._stop_server()
            raise
        self.scene = SkillScene(self.visualizer)
        arm = session.arm  # type: ignore[attr-defined]
        # a browser gets the server's scene in the order it was built: the camera, the tube, the table and
        # the bottle, the robot's meshes last (a software-rendering browser takes seconds over their
        # materials), so the first view is framed on the arm, the tube and the bottle
        cylinder = session.controller.cylinder  # type: ignore[attr-defined]
        self._frame_camera(cylinder.centers, arm.ee_position())
        self.scene.add_cylinder("active", cylinder, colour="blue", opacity=0.25)
        self._drawn_version = session.cylinder_version  # type: ignore[attr-defined]
        self.scene.add_environment(arm.environment_geoms())
        path = str(find_model_file("panda/panda.xml"))
        model = pin.buildModelFromMJCF(path)
        visual = pin.buildGeomFromMJCF(model, path, pin.GeometryType.VISUAL)
        self._robot = MeshcatVisualizer(model, visual, visual)
        self._robot.initViewer(viewer=self.visualizer)
        self._robot.loadViewerModel(rootNodeName="robot")
        self._full_q = pin.neutral(model)
        model_mj = arm.model
        self._finger_qpos = [
            int(model_mj.joint(name).qposadr[0]) for name in ("panda_finger_joint1", "panda_finger_joint2")
        ]
        arrow = geometry.MeshLambertMaterial(color=0xFF8800)
        self.visualizer["command"]["shaft"].set_object(geometry.Cylinder(1.0, 0.006), arrow)
        self.visualizer["command"]["head"].set_object(
            geometry.Cylinder(1.0, radiusTop=0.0, radiusBottom=0.016), arrow
        )
        self._text: tuple[str, ...] = ()
        self._arrow_visible: bool | None = None
        self._preview_shown = True
        self._last_tube = -math.inf
        self._last_text = -math.inf
        self._frame: _Frame | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.frames_sent = 0
        self.error = ""
        self.update(session.snapshot())  # type: ignore[attr-defined]
        self._thread = threading.Thread(target=self._run, name="sctqp-live-view", daemon=True)
        self._thread.start()

    def _frame_camera(self, centers: np.ndarray, hand: np.ndarray) -> None:
        """Aim the camera at the robot's base, the hand (3,) m, the tube's centres (N, 3) m, the bottle and
        the text board above them (placed here, :attr:`_board_pose`)."""
        points = np.vstack([centers, hand[None, :], [[0.6, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.9]]])
        centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
        self._board_pose = self._board(np.array([centre[0], centre[1] + 0.75, centre[2] + 0.3]))
        half_width = self._board_pose[:3, 0] * BOARD_SIZE[0] / 2.0
        board_points = self._board_pose[:3, 3] + np.array([half_width, -half_width])
        # the server replays its scene tree to a new browser top-level node by node in the order each was
        # first sent: the camera's nodes before "/meshcat" (everything drawn), so a browser that is still
        # compiling the robot's materials already looks from the right place
        for node in ("/Cameras/default", "/Grid", "/Axes"):
            self.visualizer[node].set_transform(np.eye(4))
        self.scene.frame(np.vstack([points, board_points]), direction=CAMERA_DIRECTION, margin=1.25)

    @staticmethod
    def _board(position: np.ndarray) -> np.ndarray:
        """(4, 4) pose of the text board at ``position``: upright, facing the camera."""
        normal = np.array([CAMERA_DIRECTION[0], CAMERA_DIRECTION[1], 0.0])
        normal /= np.linalg.norm(normal)
        pose = np.eye(4)
        pose[:3, 0] = [-normal[1], normal[0], 0.0]
        pose[:3, 1] = [0.0, 0.0, 1.0]
        pose[:3, 2] = normal
        pose[:3, 3] = position
        return pose

    def show(self, session: object) -> None:
        """Show ``session`` from now on (a session of the same task rebuilt at another control rate)."""
        self.session = session
        self._drawn_version = -1  # its tube is drawn afresh
        self.update(session.snapshot())  # type: ignore[attr-defined]

    def update(self, snapshot: Snapshot) -> None:
        """Hand the view the session's state now (cheap: copies; the thread draws it)."""
        session = self.session
        arm = session.arm  # type: ignore[attr-defined]
        q = np.concatenate([arm.q(), arm.data.qpos[self._finger_qpos]])
        preview = None
        phase = snapshot.preview_phase
        if snapshot.correction != "off" and math.isfinite(phase):
            skill = session.template.active.skill  # type: ignore[attr-defined]
            with contextlib.suppress(Exception):  # a skill refusing a preview must not stop the loop
                preview = skill.preview_position(phase)
        frame = _Frame(
            snapshot=snapshot,
            q=q,
            cylinder=session.controller.cylinder,  # type: ignore[attr-defined]
            cylinder_version=session.cylinder_version,  # type: ignore[attr-defined]
            original_directrix=session.original_directrix,  # type: ignore[attr-defined]
            preview=preview,
        )
        with self._lock:
            self._frame = frame

    def _run(self) -> None:
        import time

        period = 1.0 / VIEW_RATE
        next_frame = time.monotonic()
        while not self._stop.wait(max(0.0, next_frame - time.monotonic())):
            next_frame = max(next_frame + period, time.monotonic() - period)
            with self._lock:
                frame, self._frame = self._frame, None
            if frame is None:
                continue
            try:
                self._draw(frame)
                self.frames_sent += 1
            except Exception as error:  # a broken server ends the view, never the session
                self.error = f"{type(error).__name__}: {error}"
                return

    def _draw(self, frame: _Frame) -> None:
        import time

        import meshcat.geometry as geometry

        self._full_q[: len(frame.q)] = frame.q
        self._robot.display(self._full_q)
        snapshot = frame.snapshot
        now = time.monotonic()
        if frame.cylinder_version != self._drawn_version and (
            snapshot.correction != "correcting" or now - self._last_tube >= 1.0 / TUBE_RATE
        ):
            self._drawn_version = frame.cylinder_version
            self._last_tube = now
            self.scene.add_cylinder("active", frame.cylinder, colour="blue", opacity=0.25)  # type: ignore[arg-type]
            if frame.original_directrix is not None:
                self.scene.add_trajectory("original_directrix", frame.original_directrix, colour="grey")
                self.scene.add_trajectory(
                    "deformed_directrix",
                    frame.cylinder.centers,  # type: ignore[attr-defined]
                    colour="red",
                )
            else:
                self.visualizer["trajectories"].delete()
        # the server keeps every property sent for a browser that connects later: send changes only
        if frame.preview is not None:
            self.scene.add_point("preview", frame.preview, radius=0.012, colour="red")
        elif self._preview_shown:
            self.visualizer["points"].delete()
        self._preview_shown = frame.preview is not None
        arrow = arrow_transforms(snapshot.position, snapshot.command)
        if (arrow is not None) != self._arrow_visible:
            self._arrow_visible = arrow is not None
            self.visualizer["command"].set_property("visible", self._arrow_visible)
        if arrow is not None:
            self.visualizer["command"]["shaft"].set_transform(arrow[0])
            self.visualizer["command"]["head"].set_transform(arrow[1])
        text = board_lines(snapshot)
        if text != self._text and now - self._last_text >= 1.0 / TEXT_RATE:
            self._text = text
            self._last_text = now
            texture = geometry.ImageTexture(geometry.PngImage(text_png(list(text))))
            board = self.visualizer["status_text"]
            board.set_object(
                geometry.Box([BOARD_SIZE[0], BOARD_SIZE[1], 0.002]), geometry.MeshBasicMaterial(map=texture)
            )
            board.set_transform(self._board_pose)

    def close(self) -> None:
        """Stop the thread and the meshcat server."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._stop_server()
        with contextlib.suppress(Exception):
            self.visualizer.window.zmq_socket.close(linger=0)

    def _stop_server(self) -> None:
        self._server.kill()
        with contextlib.suppress(Exception):
            self._server.wait(timeout=2.0)
        for pipe in (self._server.stdin, self._server.stdout):
            with contextlib.suppress(Exception):
                if pipe is not None:
                    pipe.close()
