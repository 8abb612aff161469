"""MuJoCo simulation: the scene (MujocoArm) and its errors. The only sctqp package that imports mujoco."""

from sctqp.sim.scene import MujocoArm, SimulationError

PandaScene = MujocoArm  # the architecture's other name for the Panda scene: use MujocoArm.panda()

__all__ = ["MujocoArm", "PandaScene", "SimulationError"]
