"""Open-loop replay of a joint trajectory on the free-floating plant, independent of the GJM.

The joints follow q(t) exactly; the base obeys the plant's equations of motion (unactuated rows of
M vdot + C v = tau_g): M_bb a_b = tau_g,b - (C v)_b - M_bm qdd. This uses the mass matrix and bias terms only,
not momentum conservation, so it checks the planner's momentum-based base prediction independently.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from models.plant import ArmHandles


@dataclass
class Replay:
    """Sampled result of a replay: times, base pose and velocity, EE position, joint angles."""

    t: np.ndarray
    base: np.ndarray
    base_v: np.ndarray
    ee: np.ndarray
    q: np.ndarray


def replay_free_floating(handles: ArmHandles, joints: PiecewisePolynomial, base0: np.ndarray,
                         base_v0: np.ndarray | None = None, step: float = 2e-3,
                         t_end: float | None = None) -> Replay:
    """RK4 integration of the base under prescribed joints from ``joints`` (q, qd, qdd by differentiation)."""
    plant = handles.plant
    ctx = plant.CreateDefaultContext()
    qd_traj, qdd_traj = joints.derivative(1), joints.derivative(2)
    bq, jq, bv, jv = handles.base_q, handles.joint_q, handles.base_v, handles.joint_v
    nq, nv = plant.num_positions(), plant.num_velocities()
    t0 = joints.start_time()
    t_end = joints.end_time() if t_end is None else t_end
    steps = max(1, int(np.ceil((t_end - t0) / step - 1e-9)))
    h = (t_end - t0) / steps
    ee_frame = handles.ee_frame

    def set_state(t: float, xb: np.ndarray) -> None:
        q = np.zeros(nq)
        v = np.zeros(nv)
        q[bq], v[bv] = xb[:3], xb[3:]
        q[jq] = joints.value(t).ravel()
        v[jv] = qd_traj.value(t).ravel()
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)

    def f(t: float, xb: np.ndarray) -> np.ndarray:
        set_state(t, xb)
        m = plant.CalcMassMatrix(ctx)
        rhs = plant.CalcGravityGeneralizedForces(ctx) - plant.CalcBiasTerm(ctx)
        ab = np.linalg.solve(m[np.ix_(bv, bv)], rhs[bv] - m[np.ix_(bv, jv)] @ qdd_traj.value(t).ravel())
        return np.concatenate([xb[3:], ab])

    x = np.concatenate([np.asarray(base0, float), np.zeros(3) if base_v0 is None else np.asarray(base_v0, float)])
    ts = t0 + h * np.arange(steps + 1)
    xs = np.empty((steps + 1, 6))
    ee = np.empty((steps + 1, 3))
    for k, t in enumerate(ts):
        xs[k] = x
        set_state(t, x)
        ee[k] = ee_frame.CalcPoseInWorld(ctx).translation()
        if k == steps:
            break
        k1 = f(t, x)
        k2 = f(t + h / 2, x + h / 2 * k1)
        k3 = f(t + h / 2, x + h / 2 * k2)
        k4 = f(t + h, x + h * k3)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    q = np.array([joints.value(t).ravel() for t in ts])
    return Replay(t=ts, base=xs[:, :3], base_v=xs[:, 3:], ee=ee, q=q)
