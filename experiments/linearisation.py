"""How much motion freedom each treatment of the section constraint keeps, against an exact NLP (casadi).

Usage: ``python experiments/linearisation.py [--states 10] [--directions 32] [--closed-loop S]
[--orientation N] [--orientation-closed-loop S] [--orientation-only]``.
Results: EXPERIMENTS.md.

At tick states sampled from a kinematic closed loop (Panda and JACO2, the bundled learned cylinder, a random
user), the tick's feasible set of joint velocities v is built five ways, the section held fixed
(``tangent_step=None``) and the horizon tau = 1 / rows.gain the rows use:

* ``ngon4/8/16``: the controller's polytope rows (an inscribed n-gon), ``barrier``: its barrier row;
* ``cone``: the exact cone on the linearised prediction ||W B^T (p + J v tau - m)|| <= chi (clarabel);
* ``nlp``: the exact constraint on the true next position ||W B^T (p(q + v tau) - m)|| <= chi (IPOPT through
  casadi, kinematics from :mod:`sctqp.robot.casadi_kinematics`).

With ``--closed-loop S``: each treatment also drives a kinematic closed loop (pinocchio, 1 kHz) for S s per
adversarial user of tests/test_closed_loop.py; the cone and the NLP replace the controller's answer by the
solution of the same tick objective under their constraint (v = 0 when that solver fails), and the loop
counts the ticks whose end effector is outside the cylinder (level > 1) and the worst level.

Motion freedom: the area, in the section plane, of the next positions p(q + v tau) reachable with feasible v,
from support points in ``directions`` directions (convex hull), relative to the NLP's. Also: the worst true
level at the horizon over the support points (above 1: the treatment lets the next position leave the
section), and the time to solve the tick (the controller's step for the rows; one clarabel / IPOPT solve).

With ``--orientation N``: the orientation cone (10 degrees about the start orientation, the tool axis z) at N
states of a 1 kHz loop whose user turns the tool axis against the cone's wall, two ways: ``cone_row`` (the
controller's :class:`~sctqp.control.constraints.OrientationCone` row with its other rows) and ``nlp`` (the
exact section and the exact cone z_ref . R(q + v tau) a >= cos theta). Orientation freedom: the area of the
next tool axes z(q + v tau) reachable (tangent plane at z, support points, convex hull) relative to the
NLP's; the worst angle beyond the cone at the horizon; the time per tick. With ``--orientation-closed-loop
S``: each drives a kinematic loop at 100 Hz and 1 kHz for S s per angular user (max angle beyond the cone,
worst level, NLP failures). ``--orientation-only`` skips the section treatments.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import casadi as ca
import numpy as np
from scipy.optimize import linprog

from sctqp.control import (
    AngularVelocityMapping,
    ControllerConfig,
    CylinderRowSettings,
    LinearVelocityMapping,
    SharedController,
)
from sctqp.control.constraints import OrientationCone
from sctqp.control.oracles import solve_exact_conic
from sctqp.control.orientation import FixedOrientation
from sctqp.cylinder import GeneralizedCylinder
from sctqp.demos import load_example_demonstrations
from sctqp.learning import KMP
from sctqp.robot import RobotModel
from sctqp.robot.casadi_kinematics import frame_pose_function
from sctqp.robot.ik import solve_position_ik
from sctqp.sim import users as scripted
from sctqp.sim.loop import Observation

ROW_TREATMENTS = {
    "ngon4": CylinderRowSettings(mode="polytope", n_sides=4, tangent_step=None),
    "ngon8": CylinderRowSettings(mode="polytope", n_sides=8, tangent_step=None),
    "ngon16": CylinderRowSettings(mode="polytope", n_sides=16, tangent_step=None),
    "barrier": CylinderRowSettings(mode="barrier", tangent_step=None),
}


def sample_states(
    robot: RobotModel, cylinder: GeneralizedCylinder, n_states: int, seed: int
) -> list[np.ndarray]:
    """Configurations (nq,) every 0.1 s of a kinematic closed loop (ngon8, random user)."""
    controller = SharedController(robot, cylinder, LinearVelocityMapping("world"),
                                  ControllerConfig(rows=ROW_TREATMENTS["ngon8"]))  # fmt: skip
    user = scripted.RandomUser(np.random.default_rng(seed), hold_time=0.25)
    q = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
    dt = controller.config.dt
    states = []
    query = cylinder.locate(robot.kinematics(q)[0], None)
    for k in range(int(n_states * 0.1 / dt)):
        t = k * dt
        p = robot.kinematics(q)[0]
        observation = Observation(
            t, q, p, query.phase, query.level, query.margin, query.center, query.tangent, query.basis, None
        )
        result = controller.step(q, user(t, observation), t, t)
        query = controller.last_query
        q = robot.integrate(q, result.velocity, dt)
        if k % int(0.1 / dt) == int(0.1 / dt) - 1:
            states.append(q.copy())
    return states


class ExactTick:
    """The tick problem with the section constraint at the true next position, and optionally the exact
    orientation cone z_ref . R(q + v tau) a >= cos theta, as an IPOPT NLP."""

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot
        self.pose = frame_pose_function(robot)
        nv = robot.nv
        v = ca.SX.sym("v", nv)
        base = ca.SX.sym("base", nv)  # joint positions at the tick
        tau = ca.SX.sym("tau")
        lin = ca.SX.sym("lin", 2, 3)  # W B^T
        center = ca.SX.sym("center", 3)
        objective_h = ca.SX.sym("objective_h", nv, nv)
        objective_g = ca.SX.sym("objective_g", nv)
        direction = ca.SX.sym("direction", 3)  # linear objective on the next position (support points)
        weight = ca.SX.sym("weight")  # 1: the tick's objective, 0: the support objective only
        tool_axis = ca.SX.sym("tool_axis", 3)  # a, end-effector frame
        reference_axis = ca.SX.sym("reference_axis", 3)  # z_ref, world
        axis_direction = ca.SX.sym("axis_direction", 3)  # linear objective on the next tool axis
        p_next, rotation_next = self.pose(base + v * tau)
        z_next = rotation_next @ tool_axis
        y = lin @ (p_next - center)
        objective = (
            weight * (0.5 * ca.dot(v, objective_h @ v) + ca.dot(objective_g, v))
            - ca.dot(direction, p_next)
            - ca.dot(axis_direction, z_next)
        )
        parameters = ca.vertcat(
            base, tau, ca.vec(lin), center, ca.vec(objective_h), objective_g, direction, weight, tool_axis,
            reference_axis, axis_direction,
        )  # fmt: skip
        constraints = ca.vertcat(ca.dot(y, y), ca.dot(reference_axis, z_next))
        problem = {"x": v, "p": parameters, "f": objective, "g": constraints}
        options = {"ipopt.print_level": 0, "print_time": False, "ipopt.tol": 1e-10, "ipopt.sb": "yes"}
        self.solver = ca.nlpsol("exact_tick", "ipopt", problem, options)

    def solve(self, q, problem, direction=None, weight=1.0, cone=None, axis_direction=None):
        """(v (nv,), status) of the exact tick (weight 1) or of a support point along ``direction`` (3,) of
        the next position or ``axis_direction`` (3,) of the next tool axis; cone: (tool axis a (3,), z_ref
        (3,), half-angle theta rad) for the exact orientation cone, None for none."""
        nv = self.robot.nv
        query = problem.query
        lin = np.asarray(query.whitening) @ np.asarray(query.basis).T
        direction = np.zeros(3) if direction is None else direction
        axis_direction = np.zeros(3) if axis_direction is None else axis_direction
        tool_axis, reference_axis, cos_half = (
            (np.array([0.0, 0.0, 1.0]), np.zeros(3), -np.inf)
            if cone is None
            else (cone[0], cone[1], math.cos(cone[2]))
        )
        parameters = np.concatenate([
            self.robot.joint_positions(q), [problem.horizon], lin.ravel(order="F"), np.asarray(query.center),
            problem.H[:nv, :nv].ravel(order="F"), problem.g[:nv], direction, [weight], tool_axis,
            reference_axis, axis_direction,
        ])  # fmt: skip
        solution = self.solver(x0=np.zeros(nv), p=parameters, lbx=problem.l_box[:nv], ubx=problem.u_box[:nv],
                               lbg=[-np.inf, cos_half], ubg=[problem.chi**2, np.inf])  # fmt: skip
        return np.array(solution["x"]).ravel(), self.solver.stats()["return_status"]


def true_offset(robot, q, v, tau, problem) -> tuple[np.ndarray, float]:
    """Section-plane offset (2,) m of p(q + v tau) from p(q), and its true level in the tick's section."""
    query = problem.query
    p_next = robot.kinematics(robot.integrate(q, v, tau))[0]
    offset = np.asarray(query.basis).T @ (p_next - problem.position)
    whitened = np.asarray(query.whitening) @ np.asarray(query.basis).T @ (p_next - np.asarray(query.center))
    return offset, float(np.linalg.norm(whitened) / problem.chi)


def hull_area(points: np.ndarray) -> float:
    """Area (m^2) of the convex hull of 2-D points (monotone chain)."""
    pts = sorted(map(tuple, points))
    if len(pts) < 3:
        return 0.0

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    hull = np.array(lower[:-1] + upper[:-1])
    x, y = hull[:, 0], hull[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def support_velocity(name, problem, world_direction) -> np.ndarray | None:
    """argmax of world_direction . (J v tau) over the treatment's feasible v (LP or clarabel SOCP)."""
    nv = problem.nv
    c = -(world_direction @ problem.linear_jacobian) * problem.horizon
    if name == "cone":
        linear = dataclasses.replace(problem, H=np.zeros_like(problem.H), g=np.concatenate([c, [0.0]]))
        solution = solve_exact_conic(linear)
        return None if solution.x is None else solution.x[:nv]
    rows = problem.C[:, :nv]
    active = problem.u < 1e12
    bounds = list(zip(problem.l_box[:nv], problem.u_box[:nv], strict=True))
    result = linprog(c, A_ub=rows[active], b_ub=problem.u[active], bounds=bounds, method="highs")
    return result.x if result.success else None


ADVERSARIAL = {
    "random": lambda: scripted.RandomUser(np.random.default_rng(1), hold_time=0.25),
    "outward_push": lambda: scripted.OutwardPushUser(forward=0.3),
    "oscillating": lambda: scripted.OscillatingUser(
        axis=(0.0, 1.0, 1.0), frequency=3.0, offset=(0.3, 0.0, 0.0)
    ),
    "stuck": lambda: scripted.StuckUser((1.0, -1.0, 1.0)),
}


def closed_loop_exits(robot, cylinder, name, duration, exact) -> tuple[int, int, float]:
    """(exits, ticks, worst level) of ``name`` driving a kinematic loop under every adversarial user."""
    rows = ROW_TREATMENTS.get(name, ROW_TREATMENTS["ngon8"])
    controller = SharedController(
        robot, cylinder, LinearVelocityMapping("world"), ControllerConfig(rows=rows)
    )
    dt = controller.config.dt
    exits, ticks, worst = 0, 0, 0.0
    for make_user in ADVERSARIAL.values():
        user = make_user()
        controller.reset()
        q = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
        query = cylinder.locate(robot.kinematics(q)[0], None)
        command, command_time = np.zeros(3), -math.inf
        for k in range(round(duration / dt)):
            t = k * dt
            p = robot.kinematics(q)[0]
            observation = Observation(
                t,
                q,
                p,
                query.phase,
                query.level,
                query.margin,
                query.center,
                query.tangent,
                query.basis,
                None,
            )
            new_command = user(t, observation)
            if new_command is not None:
                command, command_time = new_command, t
            result = controller.step(q, command, command_time, t)
            v = result.velocity
            if name in ("cone", "nlp") and controller.last_query is not None:
                problem = controller.tick_problem()
                if name == "cone":
                    solution = solve_exact_conic(problem)
                    v = np.zeros(robot.nv) if solution.x is None else solution.x[: robot.nv]
                else:
                    v, status = exact.solve(q, problem)
                    if status != "Solve_Succeeded":
                        v = np.zeros(robot.nv)
            query = controller.last_query or query
            q = robot.integrate(q, v, dt)
            level = cylinder.locate(robot.kinematics(q)[0]).level
            exits += level > 1.0
            ticks += 1
            worst = max(worst, level)
    return exits, ticks, worst


# ------------------------------------------------------------------ the orientation cone
ORIENTATION_HALF_ANGLE = math.radians(10.0)
ANGULAR_USERS = ("outward", "random", "bang_bang", "switching")


class AngularUser:
    """Angular-velocity commands (world frame) pushing the tool axis out of its cone (the users of
    tests/test_orientation_cone.py): "outward" (away from z_ref plus a tangential part), "random" (uniform,
    held 0.05 s), "bang_bang" (full deflection, outward 60 % of the time, every 5 ticks), "switching"
    (outward, back, tangential, outward + tangential, 3 ticks each)."""

    def __init__(self, kind: str, robot: RobotModel, reference: FixedOrientation, dt: float) -> None:
        self.kind, self.robot, self.reference, self.dt = kind, robot, reference, dt
        self.rng = np.random.default_rng(0)
        self.held = np.zeros(3)
        self.k = 0

    def _outward(self, q) -> tuple[np.ndarray, np.ndarray]:
        z = self.robot.kinematics(q)[1] @ self.reference.tool_axis
        axis = np.cross(self.reference.rotation @ self.reference.tool_axis, z)
        if np.linalg.norm(axis) < 1e-9:
            axis = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return axis, np.cross(z, axis)

    def __call__(self, q) -> np.ndarray:
        k, self.k = self.k, self.k + 1
        if self.kind == "random":
            if k % max(1, round(0.05 / self.dt)) == 0:
                self.held = self.rng.uniform(-1.0, 1.0, 3)
            return self.held
        axis, tangential = self._outward(q)
        if self.kind == "outward":
            return axis + 0.5 * tangential
        if self.kind == "bang_bang":
            if k % 5 == 0:
                outward = axis + np.sign(self.rng.uniform(-1.0, 1.0)) * tangential
                self.held = outward if self.rng.uniform() < 0.6 else np.sign(self.rng.uniform(-1.0, 1.0, 3))
            return self.held
        return (axis, -axis, tangential, axis + tangential)[(k // 3) % 4]


def orientation_controller(robot, cylinder, reference, dt) -> SharedController:
    """The tick with the angular mapping, ngon8 rows (section held fixed) and the orientation cone."""
    config = ControllerConfig(dt=dt, rows=ROW_TREATMENTS["ngon8"])
    return SharedController(robot, cylinder, AngularVelocityMapping("world"), config,
                            extra_blocks=[OrientationCone(reference)])  # fmt: skip


def cone_angle(robot, q, reference) -> float:
    """Angle (rad) between the tool axis at q and the reference axis."""
    z = robot.kinematics(q)[1] @ reference.tool_axis
    return math.acos(float(np.clip(z @ (reference.rotation @ reference.tool_axis), -1.0, 1.0)))


def orientation_states(robot, cylinder, n_states) -> tuple[list[np.ndarray], FixedOrientation]:
    """Configurations (nq,) every 0.1 s of a 1 kHz kinematic loop with the outward angular user, after the
    first 0.5 s (the tool axis on the cone's wall), and the reference (the start orientation, 10 degrees)."""
    q = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
    reference = FixedOrientation(robot.kinematics(q)[1], ORIENTATION_HALF_ANGLE)
    controller = orientation_controller(robot, cylinder, reference, 0.001)
    user = AngularUser("outward", robot, reference, 0.001)
    states = []
    for k in range(500 + n_states * 100):
        t = k * 0.001
        q = robot.integrate(q, controller.step(q, user(q), t, t).velocity, 0.001)
        if k >= 500 and k % 100 == 99:
            states.append(q.copy())
    return states, reference


def orientation_freedom(robot, cylinder, exact, n_states, n_directions) -> dict[str, dict[str, list[float]]]:
    """Per treatment ("cone_row": the controller's rows, "nlp": exact section and cone): the area of the next
    tool axes z(q + v tau) reachable (tangent plane at z, support points, convex hull) relative to the
    NLP's, the worst angle beyond the cone at the horizon (rad) and the time per tick (s)."""
    states, reference = orientation_states(robot, cylinder, n_states)
    controller = orientation_controller(robot, cylinder, reference, 0.001)
    z_ref = reference.rotation @ reference.tool_axis
    cone = (reference.tool_axis, z_ref, reference.half_angle)
    out = {name: {"ratio": [], "excess": [], "time": []} for name in ("cone_row", "nlp")}
    for q in states:
        controller.reset()
        controller.step(q, np.zeros(3), 0.0, 0.0)
        problem = controller.tick_problem()
        start = time.perf_counter()
        for _ in range(20):
            controller.step(q, np.array([0.5, 0.5, 0.0]), 0.0, 0.0)
        out["cone_row"]["time"].append((time.perf_counter() - start) / 20)
        start = time.perf_counter()
        exact.solve(q, problem, cone=cone)
        out["nlp"]["time"].append(time.perf_counter() - start)
        _, rotation, jacobian = robot.kinematics(q)
        z = rotation @ reference.tool_axis
        e1 = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(z, e1)
        tau = problem.horizon
        nv = robot.nv
        rows, active = problem.C[:, :nv], problem.u < 1e12
        bounds = list(zip(problem.l_box[:nv], problem.u_box[:nv], strict=True))
        areas = {}
        for name in ("cone_row", "nlp"):
            points, excess = [], []
            for angle in np.linspace(0.0, 2.0 * math.pi, n_directions, endpoint=False):
                t = math.cos(angle) * e1 + math.sin(angle) * e2
                if name == "nlp":
                    v, status = exact.solve(q, problem, weight=0.0, cone=cone, axis_direction=t)
                    if status != "Solve_Succeeded":
                        continue
                else:
                    c = -(np.cross(z, t) @ jacobian[3:]) * tau  # max t . (J_w v x z) tau
                    result = linprog(
                        c, A_ub=rows[active], b_ub=problem.u[active], bounds=bounds, method="highs"
                    )
                    if not result.success:
                        continue
                    v = result.x
                q_next = robot.integrate(q, v, tau)
                z_next = robot.kinematics(q_next)[1] @ reference.tool_axis
                points.append((e1 @ z_next, e2 @ z_next))
                excess.append(cone_angle(robot, q_next, reference) - reference.half_angle)
            areas[name] = hull_area(np.array(points))
            out[name]["excess"].append(max(excess) if excess else math.nan)
        for name in ("cone_row", "nlp"):
            out[name]["ratio"].append(areas[name] / areas["nlp"])
    return out


def orientation_closed_loop(robot, cylinder, exact, name, kind, dt, duration) -> tuple[float, float, int]:
    """(max angle beyond the cone (rad), worst level, NLP failures) of a kinematic loop at period dt under
    the angular user ``kind``; "nlp" replaces the controller's answer by the exact tick's (v = 0 on a
    failure)."""
    q = solve_position_ik(robot, cylinder.centers[10], robot.q_home)
    reference = FixedOrientation(robot.kinematics(q)[1], ORIENTATION_HALF_ANGLE)
    controller = orientation_controller(robot, cylinder, reference, dt)
    cone = (reference.tool_axis, reference.rotation @ reference.tool_axis, reference.half_angle)
    user = AngularUser(kind, robot, reference, dt)
    worst_excess, worst_level, failures = -math.inf, 0.0, 0
    for k in range(round(duration / dt)):
        t = k * dt
        v = controller.step(q, user(q), t, t).velocity
        if name == "nlp" and controller.last_query is not None:
            v, status = exact.solve(q, controller.tick_problem(), cone=cone)
            if status != "Solve_Succeeded":
                v, failures = np.zeros(robot.nv), failures + 1
        q = robot.integrate(q, v, dt)
        worst_excess = max(worst_excess, cone_angle(robot, q, reference) - reference.half_angle)
        worst_level = max(worst_level, cylinder.locate(robot.kinematics(q)[0]).level)
    return worst_excess, worst_level, failures


def orientation_report(robot, arm_name, cylinder, exact, args) -> tuple[list[str], list[str]]:
    """Table lines of the orientation cone: (freedom, horizon excess, time), (closed loops)."""
    freedom, loops = [], []
    results = orientation_freedom(robot, cylinder, exact, args.orientation, args.directions)
    for name, result in results.items():
        r = np.array(result["ratio"])
        excess = math.degrees(max(result["excess"]))
        tick_us = np.median(result["time"]) * 1e6
        freedom.append(
            f"| {arm_name} | {name} | {np.median(r):.3f} ({r.min():.3f}) | {excess:.4f} | {tick_us:.0f} |"
        )
    if args.orientation_closed_loop > 0.0:
        for dt in (0.01, 0.001):
            for name in ("cone_row", "nlp"):
                for kind in ANGULAR_USERS:
                    excess, level, failures = orientation_closed_loop(
                        robot, cylinder, exact, name, kind, dt, args.orientation_closed_loop
                    )
                    cells = [arm_name, f"{round(1 / dt)} Hz", name, kind, f"{math.degrees(excess):.4f}",
                             f"{level:.4f}", str(failures)]  # fmt: skip
                    loops.append("| " + " | ".join(cells) + " |")
    return freedom, loops


def print_orientation(freedom: list[str], loops: list[str]) -> None:
    print()
    print("| arm | orientation cone | axis area / exact: median (min) | worst angle beyond the cone at the "
          "horizon (deg) | time per tick (us) |")  # fmt: skip
    print("| --- | --- | --- | --- | --- |")
    print("\n".join(freedom))
    if loops:
        print()
        print("| arm | rate | orientation cone | angular user | max angle beyond the cone (deg) | worst "
              "level | NLP failures |")  # fmt: skip
        print("| --- | --- | --- | --- | --- | --- | --- |")
        print("\n".join(loops))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--states", type=int, default=10)
    parser.add_argument("--directions", type=int, default=32)
    parser.add_argument("--closed-loop", type=float, default=0.0, help="s per adversarial user (0: skip)")
    parser.add_argument(
        "--orientation", type=int, default=0, help="states for the orientation cone (0: skip)"
    )
    parser.add_argument("--orientation-closed-loop", type=float, default=0.0, help="s per angular user")
    parser.add_argument("--orientation-only", action="store_true", help="skip the section treatments")
    args = parser.parse_args()
    cylinder = GeneralizedCylinder.from_kmp(
        KMP.fit(load_example_demonstrations(), rng=np.random.default_rng(0))
    )
    names = [*ROW_TREATMENTS, "cone", "nlp"]
    orientation_lines: tuple[list[str], list[str]] = ([], [])
    if not args.orientation_only:
        print("| arm | treatment | area / exact: median (min) | worst true level at the horizon |", end="")
        print(" time per tick (us) |")
        print("| --- | --- | --- | --- | --- |")
    for arm_name in ("panda", "jaco2"):
        robot = getattr(RobotModel, arm_name)()
        exact = ExactTick(robot)
        if args.orientation > 0:
            lines = orientation_report(robot, arm_name, cylinder, exact, args)
            orientation_lines[0].extend(lines[0])
            orientation_lines[1].extend(lines[1])
        if args.orientation_only:
            continue
        controllers = {
            name: SharedController(
                robot, cylinder, LinearVelocityMapping("world"), ControllerConfig(rows=rows)
            )
            for name, rows in ROW_TREATMENTS.items()
        }
        ratios = {name: [] for name in names}
        levels = {name: [] for name in names}
        times = {name: [] for name in names}
        for q in sample_states(robot, cylinder, args.states, seed=1):
            problems = {}
            for name, controller in controllers.items():
                controller.reset()
                controller.step(q, np.zeros(3), 0.0, 0.0)
                problems[name] = controller.tick_problem()
                start = time.perf_counter()
                for _ in range(20):
                    controller.step(q, np.array([0.5, 0.5, 0.0]), 0.0, 0.0)
                times[name].append((time.perf_counter() - start) / 20)
            reference = problems["ngon8"]
            start = time.perf_counter()
            solve_exact_conic(reference)
            times["cone"].append(time.perf_counter() - start)
            start = time.perf_counter()
            exact.solve(q, reference)
            times["nlp"].append(time.perf_counter() - start)
            basis = np.asarray(reference.query.basis)
            areas, worst = {}, {}
            for name in names:
                points, state_levels = [], []
                for angle in np.linspace(0.0, 2.0 * math.pi, args.directions, endpoint=False):
                    world_direction = basis @ np.array([math.cos(angle), math.sin(angle)])
                    if name == "nlp":
                        v, status = exact.solve(q, reference, world_direction, weight=0.0)
                        if status != "Solve_Succeeded":
                            continue
                    else:
                        v = support_velocity(name, problems.get(name, reference), world_direction)
                        if v is None:
                            continue
                    offset, level = true_offset(robot, q, v, reference.horizon, reference)
                    points.append(offset)
                    state_levels.append(level)
                areas[name] = hull_area(np.array(points))
                worst[name] = max(state_levels) if state_levels else math.nan
            for name in names:
                ratios[name].append(areas[name] / areas["nlp"])
                levels[name].append(worst[name])
        for name in names:
            r = np.array(ratios[name])
            print(f"| {arm_name} | {name} | {np.median(r):.3f} ({r.min():.3f}) | {max(levels[name]):.4f} "
                  f"| {np.median(times[name]) * 1e6:.0f} |")  # fmt: skip
        if args.closed_loop > 0.0:
            for name in names:
                exits, ticks, worst = closed_loop_exits(robot, cylinder, name, args.closed_loop, exact)
                print(f"| {arm_name} | {name} | closed loop: {exits} of {ticks} ticks outside | worst level "
                      f"{worst:.4f} |")  # fmt: skip
    if args.orientation > 0:
        print_orientation(*orientation_lines)


if __name__ == "__main__":
    main()
