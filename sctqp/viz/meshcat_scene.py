"""meshcat views of a skill: robot, generalized cylinder and trajectories, as one offline HTML page.

meshcat ships its viewer JavaScript, so :meth:`SkillScene.save_html` writes a self-contained page that opens
without network access (and that headless Chromium can screenshot).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from sctqp.cylinder import GeneralizedCylinder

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
            raise ValueError(f"unknown colour {value!r}; use a 0xRRGGBB int or one of {sorted(_COLOURS)}")
        return _COLOURS[value]
    return int(value)


class SkillScene:
    """A meshcat scene showing cylinders, trajectories and, optionally, the robot.

    Args:
        visualizer: an existing ``meshcat.Visualizer``; a new one (local server, no browser) when None.
    """

    def __init__(self, visualizer: Any | None = None) -> None:
        import meshcat

        self.visualizer = visualizer if visualizer is not None else meshcat.Visualizer()
        self._robot_viewer: Any | None = None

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

        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
            raise ValueError(f"points must have shape (P >= 2, 3); got {points.shape}")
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

        node = self.visualizer["points"][name]
        node.set_object(geometry.Sphere(radius), geometry.MeshLambertMaterial(color=_colour(colour)))
        node.set_transform(transformations.translation_matrix(np.asarray(position, dtype=float)))

    def add_robot(self, mjcf_path: str | Path, q: np.ndarray, *, name: str = "robot") -> None:
        """Draw the robot of an MJCF file (its meshes, via pinocchio) at configuration ``q`` (nq,)."""
        import pinocchio as pin
        from pinocchio.visualize import MeshcatVisualizer

        model = pin.buildModelFromMJCF(str(mjcf_path))
        visual = pin.buildGeomFromMJCF(model, str(mjcf_path), pin.GeometryType.VISUAL)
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
            raise ValueError("animate_robot needs a robot: call add_robot first")
        q_path = np.asarray(q_path, dtype=float)
        if q_path.ndim != 2 or len(q_path) < 2 or not (np.isfinite(duration) and duration > 0.0):
            raise ValueError(
                f"q_path must have shape (T >= 2, n) and duration must be > 0 s; got {q_path.shape}, "
                f"{duration}"
            )
        viewer = self._robot_viewer
        model, data = viewer.model, viewer.data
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

    def set_camera(self, position: np.ndarray = (1.2, -1.2, 0.8)) -> None:
        """Place the viewer's camera at ``position`` (3,) m (world frame, z up); it looks at the origin."""
        x, y, z = (float(v) for v in position)
        # the node below "rotated" is in three.js (y-up) coordinates: world (x, y, z) = (a, -c, b)
        self.visualizer["/Cameras/default/rotated/<object>"].set_property("position", [x, z, -y])

    def save_html(self, path: str | Path) -> Path:
        """Write the current scene as a self-contained HTML page; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.visualizer.static_html())
        return path
