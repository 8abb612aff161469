"""meshcat views of a skill: robot, generalized cylinder and trajectories, as one offline HTML page.

meshcat ships its viewer JavaScript, so :meth:`SkillScene.save_html` writes a self-contained page that opens
without network access (and that headless Chromium can screenshot). By default the scene is kept in an
:class:`OfflineWindow` in this process: no meshcat server is started and no URL is printed.
"""

from __future__ import annotations

import base64
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from sctqp.demos.fileio import open_for_writing
from sctqp.errors import InvalidParameterError

if TYPE_CHECKING:
    import meshcat
    from pinocchio.visualize import MeshcatVisualizer

    from sctqp.cylinder import GeneralizedCylinder


class MeshcatCommand(Protocol):
    """A meshcat command (``meshcat.commands.SetObject``, ``SetTransform``...): ``lower()`` gives its dict."""

    def lower(self) -> dict[str, Any]: ...


#: degrees, the vertical field of view of meshcat's default camera (its viewer's PerspectiveCamera)
MESHCAT_FIELD_OF_VIEW = 75.0
_DRAWABLE_KINDS = ("box", "sphere", "ellipsoid", "cylinder", "capsule")
#: rotation (4, 4) turning a local y axis onto z
_Y_TO_Z = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


class EnvironmentGeom(Protocol):
    """A geom to draw (``sctqp.sim.SceneGeom`` is one): kind "box", "sphere", "cylinder", "capsule" or
    "ellipsoid"; size (3,) m in MuJoCo's convention (half-extents; radius; radius and half-length along local
    z); pose (4, 4) world transform; rgba in [0, 1]."""

    @property
    def name(self) -> str: ...

    @property
    def kind(self) -> str: ...

    @property
    def size(self) -> tuple[float, float, float]: ...

    @property
    def pose(self) -> np.ndarray: ...

    @property
    def rgba(self) -> tuple[float, float, float, float]: ...


class OfflineWindow:
    """A stand-in for meshcat's ``ViewerWindow`` that keeps the scene in memory instead of in a server.

    It receives the same commands a server would (set_object, set_transform, set_property, set_animation,
    delete), keeps the latest of each per scene path as the server does, and builds the static page from
    them with the viewer JavaScript bundled in the meshcat package. Use it as
    ``meshcat.Visualizer(window=OfflineWindow())``.
    """

    web_url = None

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self._new_tree = SceneTree
        self._tree = SceneTree()

    def send(self, command: MeshcatCommand) -> None:
        """Record one command in the scene tree."""
        import umsgpack
        from meshcat.servers.tree import find_node

        data = command.lower()
        kind = data["type"]
        path = [part for part in data["path"].split("/") if part]
        packed = umsgpack.packb(data)
        if kind == "delete":
            if not path:
                self._tree = self._new_tree()
                return
            parent = find_node(self._tree, path[:-1])
            parent.pop(path[-1], None)
            return
        node = find_node(self._tree, path)
        if kind == "set_object":
            node.object = packed
            node.properties = []
        elif kind == "set_transform":
            node.transform = packed
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed
        else:
            raise InvalidParameterError(
                f"an offline meshcat scene cannot handle command type {kind!r}; it handles set_object, "
                "set_transform, set_property, set_animation and delete"
            )

    def get_scene(self) -> str:
        """The scene as a self-contained HTML page (viewer JavaScript inlined, commands as base64 blobs)."""
        import meshcat
        from meshcat.servers.tree import walk

        blobs: list[bytes] = []
        for node in walk(self._tree):
            blobs.extend(blob for blob in (node.object, *node.properties) if blob is not None)
            blobs.extend(blob for blob in (node.transform, node.animation) if blob is not None)
        commands = "\n".join(
            'fetch("data:application/octet-binary;base64,'
            + base64.b64encode(blob).decode("ascii")
            + '").then(r => r.arrayBuffer()).then(b => viewer.handle_command_bytearray(new Uint8Array(b)));'
            for blob in blobs
        )
        script = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js").read_text()
        return (
            "<!DOCTYPE html>\n<html>\n<head><meta charset=utf-8><title>sctqp scene</title>\n"
            "<style>body { margin: 0; }\n"
            "#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }</style>\n"
            '</head>\n<body>\n<div id="meshcat-pane"></div>\n'
            f"<script>\n{script}\n</script>\n"
            '<script>\nvar viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));\n'
            f"{commands}\n</script>\n</body>\n</html>\n"
        )

    def open(self) -> None:
        """There is no server to open: write the page with :meth:`SkillScene.save_html` instead."""
        raise InvalidParameterError("an offline meshcat scene has no server to open; save it as HTML")

    def get_image(self) -> None:
        """There is no browser to capture: render the saved page in a browser instead."""
        raise InvalidParameterError("an offline meshcat scene cannot capture images; save it as HTML")

    def close(self) -> None:
        """Nothing to release."""


_COLOURS = {
    "blue": 0x1F77B4,
    "orange": 0xFF7F0E,
    "green": 0x2CA02C,
    "red": 0xD62728,
    "grey": 0x888888,
}


def _colour(value: int | str) -> int:
    if isinstance(value, str):
        if value not in _COLOURS:
            raise InvalidParameterError(
                f"unknown colour {value!r}; use a 0xRRGGBB int or one of {sorted(_COLOURS)}"
            )
        return _COLOURS[value]
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 0 <= value <= 0xFFFFFF:
        raise InvalidParameterError(
            f"colour must be a 0xRRGGBB int or one of {sorted(_COLOURS)}, got {value!r}"
        )
    return int(value)


def _finite_array(name: str, value: Any, unit: str) -> np.ndarray:
    """``value`` as a float64 array, or InvalidParameterError naming ``name`` if not numeric and finite."""
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"{name} must be a numeric array in {unit}, got {value!r}") from None
    if not np.all(np.isfinite(array)):
        raise InvalidParameterError(f"{name} must be finite ({unit}); got NaN or inf")
    return array


def _positive(name: str, value: float, unit: str) -> float:
    """``value`` as a float, or InvalidParameterError if it is not a finite number > 0."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise InvalidParameterError(f"{name} must be a number > 0 ({unit}), got {value!r}")
    if not (np.isfinite(value) and value > 0.0):
        raise InvalidParameterError(f"{name} must be a finite number > 0 ({unit}), got {value!r}")
    return float(value)


class SkillScene:
    """A meshcat scene showing cylinders, trajectories and, optionally, the robot.

    Args:
        visualizer: an existing ``meshcat.Visualizer`` (e.g. one connected to a live server); None: an offline
            one (:class:`OfflineWindow`: no server, nothing printed), enough for :meth:`save_html`.
    """

    def __init__(self, visualizer: meshcat.Visualizer | None = None) -> None:
        import meshcat

        self.visualizer = visualizer if visualizer is not None else meshcat.Visualizer(window=OfflineWindow())
        self._robot_viewer: MeshcatVisualizer | None = None  # set by add_robot

    def add_cylinder(
        self,
        name: str,
        cylinder: GeneralizedCylinder,
        *,
        colour: int | str = "blue",
        opacity: float = 0.3,
        n_around: int = 32,
    ) -> None:
        """Draw a cylinder's surface (translucent) and its directrix under ``/cylinders/<name>``."""
        import meshcat.geometry as geometry

        if not (np.isfinite(opacity) and 0.0 < opacity <= 1.0):
            raise InvalidParameterError(f"opacity must be in (0, 1], got {opacity!r}")
        vertices, faces = cylinder.mesh(n_around=n_around)
        material = geometry.MeshLambertMaterial(
            color=_colour(colour), opacity=opacity, transparent=opacity < 1.0
        )
        node = self.visualizer["cylinders"][name]
        node["surface"].set_object(geometry.TriangularMeshGeometry(vertices, faces), material)
        self.add_trajectory(f"{name}_directrix", cylinder.centers, colour=colour, group="cylinders")

    def add_trajectory(
        self, name: str, points: np.ndarray, *, colour: int | str = "grey", group: str = "trajectories"
    ) -> None:
        """Draw a polyline through ``points`` (P, 3) m under ``/<group>/<name>``."""
        import meshcat.geometry as geometry

        points = _finite_array("points", points, "m")
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise InvalidParameterError(f"points must have shape (P >= 2, 3) in m; got {points.shape}")
        line = geometry.Line(
            geometry.PointsGeometry(points.T.astype(np.float32)),
            geometry.LineBasicMaterial(color=_colour(colour), linewidth=2),
        )
        self.visualizer[group][name].set_object(line)

    def add_point(
        self, name: str, position: np.ndarray, *, radius: float = 0.01, colour: int | str = "red"
    ) -> None:
        """Draw a sphere of ``radius`` m at ``position`` (3,) m."""
        import meshcat.geometry as geometry
        import meshcat.transformations as transformations

        position = _finite_array("position", position, "m")
        if position.shape != (3,):
            raise InvalidParameterError(f"position must have shape (3,) in m; got {position.shape}")
        radius = _positive("radius", radius, "m")
        material = geometry.MeshLambertMaterial(color=_colour(colour))
        node = self.visualizer["points"][name]
        node.set_object(geometry.Sphere(radius), material)
        node.set_transform(transformations.translation_matrix(position))

    def add_environment(self, geoms: Iterable[EnvironmentGeom], *, group: str = "environment") -> int:
        """Draw environment geoms (e.g. ``MujocoArm.environment_geoms()``: table, bottle) under ``/<group>``.

        Returns the number of geoms drawn.

        Raises:
            InvalidParameterError: an unknown kind, a size or pose of the wrong shape or not finite.
        """
        import meshcat.geometry as geometry

        checked = []  # everything is checked before anything is drawn
        for geom in geoms:
            size = _finite_array(f"size of geom {geom.name!r}", geom.size, "m")
            pose = _finite_array(f"pose of geom {geom.name!r}", geom.pose, "m")
            rgba = _finite_array(f"rgba of geom {geom.name!r}", geom.rgba, "[0, 1]")
            if size.shape != (3,) or pose.shape != (4, 4) or rgba.shape != (4,):
                raise InvalidParameterError(
                    f"geom {geom.name!r} needs size (3,), pose (4, 4) and rgba (4,); got {size.shape}, "
                    f"{pose.shape}, {rgba.shape}"
                )
            if geom.kind not in _DRAWABLE_KINDS:
                raise InvalidParameterError(
                    f"geom {geom.name!r} has kind {geom.kind!r}; drawable kinds are {list(_DRAWABLE_KINDS)}"
                )
            checked.append((str(geom.name), geom.kind, size, pose, np.clip(rgba, 0.0, 1.0)))
        for name, kind, size, pose, rgba in checked:
            red, green, blue, alpha = (round(255 * float(c)) for c in rgba)
            material = geometry.MeshLambertMaterial(
                color=(red << 16) | (green << 8) | blue, opacity=alpha / 255, transparent=alpha < 255
            )
            node = self.visualizer[group][name]
            if kind == "box":
                node.set_object(geometry.Box(2.0 * size), material)
            elif kind == "sphere":
                node.set_object(geometry.Sphere(size[0]), material)
            elif kind == "ellipsoid":
                node.set_object(geometry.Ellipsoid(size), material)
            else:  # cylinder or capsule: meshcat's cylinder axis is its local y, MuJoCo's is z
                node["body"].set_object(geometry.Cylinder(2.0 * size[1], size[0]), material)
                node["body"].set_transform(_Y_TO_Z)
                if kind == "capsule":
                    for end, sign in (("top", 1.0), ("bottom", -1.0)):
                        offset = np.eye(4)
                        offset[2, 3] = sign * size[1]
                        node[end].set_object(geometry.Sphere(size[0]), material)
                        node[end].set_transform(offset)
            node.set_transform(pose)
        return len(checked)

    def add_robot(self, mjcf_path: str | Path, q: np.ndarray, *, name: str = "robot") -> None:
        """Draw the robot of an MJCF file (its meshes, via pinocchio) at configuration ``q`` (n <= nq,) rad.

        Joints past ``len(q)`` (e.g. the fingers) stay at the model's neutral configuration.

        Raises:
            ModelLoadError: the file cannot be loaded. InvalidParameterError: q too long or not finite.
        """
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        from sctqp.errors import ModelLoadError

        q = _finite_array("q", q, "rad")
        try:
            model = pin.buildModelFromMJCF(str(mjcf_path))
            visual = pin.buildGeomFromMJCF(model, str(mjcf_path), pin.GeometryType.VISUAL)
        except (RuntimeError, ValueError) as error:
            raise ModelLoadError(f"pinocchio could not load the MJCF file {mjcf_path}: {error}") from error
        if q.ndim != 1 or len(q) > model.nq:
            raise InvalidParameterError(
                f"q must have shape (n,) with n <= {model.nq} (the model's nq), rad; got {q.shape}"
            )
        viewer = MeshcatVisualizer(model, visual, visual)
        viewer.initViewer(viewer=self.visualizer)
        viewer.loadViewerModel(rootNodeName=name)
        full_q = pin.neutral(model)
        full_q[: len(q)] = q
        viewer.display(full_q)
        self._robot_viewer = viewer

    def animate_robot(self, q_path: np.ndarray, *, duration: float, fps: float = 25.0) -> int:
        """Animate the robot drawn by :meth:`add_robot` along ``q_path`` (T, n) rad over ``duration`` s.

        The configurations are subsampled to ``fps`` frames per second; the animation is embedded in the page
        written by :meth:`save_html` and loops. Returns the number of frames.
        """
        import meshcat.animation as animation
        import pinocchio as pin

        if self._robot_viewer is None:
            raise InvalidParameterError("animate_robot needs a robot: call add_robot first")
        viewer = self._robot_viewer
        model, data = viewer.model, viewer.data
        q_path = _finite_array("q_path", q_path, "rad")
        if q_path.ndim != 2 or len(q_path) < 2 or q_path.shape[1] > model.nq:
            raise InvalidParameterError(
                f"q_path must have shape (T >= 2, n) with n <= {model.nq} (the robot's nq), rad; "
                f"got {q_path.shape}"
            )
        duration = _positive("duration", duration, "s")
        fps = _positive("fps", fps, "frames per s")
        visual_model, visual_data = viewer.visual_model, viewer.visual_data
        n_frames = max(2, round(duration * fps))
        picks = np.linspace(0, len(q_path) - 1, n_frames).round().astype(int)
        full = pin.neutral(model)
        anim = animation.Animation(default_framerate=fps)
        for frame_index, path_index in enumerate(picks):
            full[: q_path.shape[1]] = q_path[path_index]
            pin.forwardKinematics(model, data, full)
            pin.updateGeometryPlacements(model, data, visual_model, visual_data)
            with anim.at_frame(self.visualizer, frame_index) as frame:
                for k, geometry in enumerate(visual_model.geometryObjects):
                    transform = visual_data.oMg[k].homogeneous.copy()
                    transform[:3, :3] *= np.asarray(geometry.meshScale)[None, :]
                    frame[viewer.getViewerNodeName(geometry, pin.GeometryType.VISUAL)].set_transform(
                        transform
                    )
        self.visualizer.set_animation(anim, play=True, repetitions=1000)
        return n_frames

    def set_camera(
        self, position: np.ndarray = (1.2, -1.2, 0.8), target: np.ndarray = (0.0, 0.0, 0.0)
    ) -> None:
        """Place the viewer's camera at ``position`` (3,) m looking at ``target`` (3,) m (world frame, z up).

        The user can still orbit (about ``target``) and pan.

        Raises:
            InvalidParameterError: a position or target that is not 3 finite numbers, or both equal.
        """
        position = _finite_array("position", position, "m")
        target = _finite_array("target", target, "m")
        if position.shape != (3,) or target.shape != (3,):
            raise InvalidParameterError(
                f"camera position and target must have shape (3,) in m; got {position.shape}, {target.shape}"
            )
        if np.array_equal(position, target):
            raise InvalidParameterError(f"camera position and target must differ; both are {position}")
        import meshcat.transformations as transformations

        # the viewer's orbit controls look at (and orbit about) the world origin whatever the camera's parent
        # transform: the scene (and the grid and axes) is shifted by -target instead, so that the target sits
        # at the origin; the camera sits at its offset below "rotated", in three.js (y-up) coordinates:
        # world (x, y, z) = (a, -c, b)
        shift = transformations.translation_matrix(-target)
        self.visualizer.set_transform(shift)
        for helper in ("/Grid", "/Axes"):
            self.visualizer[helper].set_transform(shift)
        self.visualizer["/Cameras/default"].set_transform(np.eye(4))
        x, y, z = (float(v) for v in position - target)
        self.visualizer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def frame(
        self, points: np.ndarray, *, direction: np.ndarray = (1.2, -1.0, 0.8), margin: float = 1.1
    ) -> np.ndarray:
        """Aim the camera so that ``points`` (P, 3) m fill the view, seen from ``direction`` (3,) (world).

        The camera looks at the centre of the points' bounding box from the distance at which their bounding
        sphere (about that centre), enlarged by ``margin``, fits meshcat's 75 degree vertical field of view.
        Returns the camera position (3,) m.

        Raises:
            InvalidParameterError: points not of shape (P >= 1, 3) or not finite, a zero or non-finite
                direction, a margin below 1.
        """
        points = _finite_array("points", points, "m")
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 1:
            raise InvalidParameterError(f"points must have shape (P >= 1, 3) in m; got {points.shape}")
        direction = _finite_array("direction", direction, "m")
        if direction.shape != (3,) or not np.linalg.norm(direction) > 0.0:
            raise InvalidParameterError(f"direction must be a nonzero (3,) vector, got {direction}")
        if not (np.isfinite(margin) and margin >= 1.0):
            raise InvalidParameterError(f"margin must be >= 1, got {margin!r}")
        centre = (points.min(axis=0) + points.max(axis=0)) / 2.0
        radius = max(float(np.linalg.norm(points - centre, axis=1).max()), 1e-3) * margin
        distance = radius / np.sin(np.radians(MESHCAT_FIELD_OF_VIEW / 2.0))
        position = centre + distance * direction / np.linalg.norm(direction)
        self.set_camera(position, centre)
        return position

    def save_html(self, path: str | Path) -> Path:
        """Write the current scene as a self-contained HTML page (atomically: the old page or the new one);
        returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        page = self.visualizer.static_html()
        with open_for_writing(path, "HTML", binary=False) as handle:
            handle.write(page)
        return path
