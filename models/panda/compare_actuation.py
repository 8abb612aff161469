"""Compare joint-velocity actuation schemes on models/panda/scene.xml (the figures in README.md).

    MUJOCO_GL=egl python models/panda/compare_actuation.py

Variants, all at the scene's 1 ms implicitfast step, built by editing the compiled model's gains:
  servo+ff    the shipped scheme: integrated position servo (kp) + velocity actuator (kv) fed v (kv + d) / kv
  servo       the integrated position servo with kv damping but no velocity feed-forward
  velocity    velocity actuators only (force kv (v (kv + d) / kv - qdot)), no position feedback
"""

from __future__ import annotations

import mujoco
import numpy as np

from sctqp.robot import find_model_file

ARM = 7


def build(variant: str) -> mujoco.MjModel:
    model = mujoco.MjModel.from_xml_path(str(find_model_file("panda/scene.xml")))
    kv = model.actuator_gainprm[ARM : 2 * ARM, 0].copy()
    if variant == "servo":
        # Move the damping into the servo (force kp (q_ref - q) - kv qdot) and drop the feed-forward actuator.
        model.actuator_biasprm[:ARM, 2] = -kv
        model.actuator_gainprm[ARM : 2 * ARM, 0] = 0.0
        model.actuator_biasprm[ARM : 2 * ARM, 2] = 0.0
    elif variant == "velocity":
        model.actuator_gainprm[:ARM, 0] = 0.0
        model.actuator_biasprm[:ARM, 1] = 0.0
    return model


def command(model: mujoco.MjModel, data: mujoco.MjData, v: np.ndarray) -> None:
    kv = model.actuator_gainprm[ARM : 2 * ARM, 0]
    data.ctrl[:ARM] = v
    if np.all(kv > 0):
        data.ctrl[ARM : 2 * ARM] = v * (kv + model.dof_damping[:ARM]) / kv


def run(variant: str) -> dict[str, float]:
    model = build(variant)
    data = mujoco.MjData(model)
    key = model.key("home").id
    results = {}

    # 1. Constant joint velocity for 1 s: error of the joint displacement against v t.
    mujoco.mj_resetDataKeyframe(model, data, key)
    q0 = data.qpos[:ARM].copy()
    v = np.array([0.3, -0.3, 0.4, 0.3, -0.5, 0.5, 0.8])
    command(model, data, v)
    worst = 0.0
    for k in range(1, 1001):
        mujoco.mj_step(model, data)
        worst = max(worst, float(np.abs(data.qpos[:ARM] - q0 - v * k * model.opt.timestep).max()))
    results["ramp max err (mrad)"] = 1e3 * worst
    results["ramp end err (mrad)"] = 1e3 * float(np.abs(data.qpos[:ARM] - q0 - v).max())

    # 2. 1 Hz sinusoidal velocity: RMS velocity error.
    mujoco.mj_resetDataKeyframe(model, data, key)
    errors = []
    for k in range(2000):
        t = (k + 1) * model.opt.timestep
        v = 0.5 * np.sin(2 * np.pi * t) * np.ones(ARM)
        command(model, data, v)
        mujoco.mj_step(model, data)
        errors.append(data.qvel[:ARM] - v)
    results["sine rms vel err (mrad/s)"] = 1e3 * float(np.sqrt(np.mean(np.square(errors))))

    # 3. Zero command, a 5 N m torque pulse on joint 2 for 0.1 s, then 1 s of rest: position left off.
    mujoco.mj_resetDataKeyframe(model, data, key)
    q0 = data.qpos[:ARM].copy()
    command(model, data, np.zeros(ARM))
    data.qfrc_applied[1] = 5.0
    mujoco.mj_step(model, data, nstep=100)
    data.qfrc_applied[1] = 0.0
    mujoco.mj_step(model, data, nstep=1000)
    results["push offset (mrad)"] = 1e3 * float(np.abs(data.qpos[:ARM] - q0).max())
    results["warnings"] = float(sum(w.number for w in data.warning))
    return results


def main() -> None:
    rows = {variant: run(variant) for variant in ("servo+ff", "servo", "velocity")}
    names = list(next(iter(rows.values())))
    print(f"{'variant':10s} " + " ".join(f"{name:>26s}" for name in names))
    for variant, values in rows.items():
        print(f"{variant:10s} " + " ".join(f"{values[name]:26.3f}" for name in names))


if __name__ == "__main__":
    main()
