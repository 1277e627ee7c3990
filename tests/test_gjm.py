"""GJM from the plant against independent answers: finite differences of an integrated free-floating motion,
the fixed-base limit, and reaction null-space dimensions (docs/physics_checks.md)."""

import numpy as np
import pytest

from models.configurations import named_configuration
from models.parameters import replace
from models.plant import make_plant
from systems.gjm import Gjm, reaction_null_space


def _momentum_about_origin(plant, ctx) -> np.ndarray:
    """[Px, Py, Lz about the world origin] from Drake's spatial momentum (not from the mass matrix)."""
    h = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
    return np.array([h.translational()[0], h.translational()[1], h.rotational()[2]])


class MomentumOde:
    """Free-floating base under prescribed joints q(t) = q0 + a sin(w t + p), from conservation of the spatial
    momentum about the world origin (an independent formulation: base velocity solved from Drake's momentum)."""

    def __init__(self, handles, q0, a, w, p, base0, vb0):
        self.h, self.plant = handles, handles.plant
        self.ctx = self.plant.CreateDefaultContext()
        self.q0, self.a, self.w, self.p = q0, a, w, p
        self._set(0.0, base0, vb0)
        self.momentum = _momentum_about_origin(self.plant, self.ctx)

    def joints(self, t):
        return self.q0 + self.a * np.sin(self.w * t + self.p), self.a * self.w * np.cos(self.w * t + self.p)

    def _set(self, t, base, vb):
        q, qd = self.joints(t)
        self.plant.SetPositions(self.ctx, self.h.positions(base, q))
        self.plant.SetVelocities(self.ctx, self.h.velocities(vb, qd))

    def base_velocity(self, t, base):
        self._set(t, base, np.zeros(3))
        rest = _momentum_about_origin(self.plant, self.ctx)
        cols = []
        for k in range(3):
            e = np.zeros(3)
            e[k] = 1.0
            self._set(t, base, e)
            cols.append(_momentum_about_origin(self.plant, self.ctx) - rest)
        return np.linalg.solve(np.array(cols).T, self.momentum - rest)

    def integrate(self, t0, base, t1, steps):
        h = (t1 - t0) / steps
        t = t0
        for _ in range(steps):
            k1 = self.base_velocity(t, base)
            k2 = self.base_velocity(t + h / 2, base + h / 2 * k1)
            k3 = self.base_velocity(t + h / 2, base + h / 2 * k2)
            k4 = self.base_velocity(t + h, base + h * k3)
            base = base + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        return base

    def ee_pose(self, t, base):
        self._set(t, base, np.zeros(3))
        x = self.h.ee_frame.CalcPoseInWorld(self.ctx)
        return x.translation(), x.rotation().matrix()


def _rotvec(r):
    angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    return w * (0.5 if angle < 1e-9 else angle / (2 * np.sin(angle)))


@pytest.mark.parametrize("config,moving", [("case_study", False), ("spatial6", False), ("spatial6", True),
                                           ("planar3", True)])
def test_gjm_matches_finite_differences_with_second_order_convergence(config, moving):
    handles = make_plant(named_configuration(config))
    n = len(handles.joint_names)
    rng = np.random.default_rng(3)
    q0 = rng.uniform(-1.0, 1.0, n) + 0.5
    a, w, p = rng.uniform(0.2, 0.6, n), rng.uniform(0.5, 2.0, n), rng.uniform(0, 2 * np.pi, n)
    base0 = np.array([0.3, -0.2, 0.4])
    vb0 = np.array([0.05, -0.03, 0.2]) if moving else None
    ode = MomentumOde(handles, q0, a, w, p, base0, vb0 if moving else np.zeros(3))
    if not moving:
        # Start at zero momentum: the base velocity is then solved from it at every instant.
        ode.momentum = np.zeros(3)
    t1 = 0.3
    base1 = ode.integrate(0.0, base0, t1, 120)
    q1, qd1 = ode.joints(t1)
    gjm = Gjm(handles, momentum=ode.momentum)
    terms = gjm.terms(base1, q1)
    v_pred = terms.ee_point @ qd1 + terms.ee_drift[3:]
    w_pred = terms.ee_pose[:3] @ qd1 + terms.ee_drift[:3]
    # The base velocity prediction itself against the momentum formulation.
    vb_pred = terms.base_coupling @ qd1 + terms.base_drift
    np.testing.assert_allclose(vb_pred, ode.base_velocity(t1, base1), atol=1e-12)
    errors, rot_errors = [], []
    for delta in (0.04, 0.02, 0.01):
        bp = ode.integrate(t1, base1, t1 + delta, 40)
        bm = ode.integrate(t1, base1, t1 - delta, 40)
        (pp, rp), (pm, rm) = ode.ee_pose(t1 + delta, bp), ode.ee_pose(t1 - delta, bm)
        errors.append(np.linalg.norm((pp - pm) / (2 * delta) - v_pred))
        rot_errors.append(np.linalg.norm(_rotvec(rp @ rm.T) / (2 * delta) - w_pred))
    scale = np.linalg.norm(v_pred)
    assert scale > 0.05
    assert errors[-1] < 1e-3 * scale
    for e_big, e_small in zip(errors, errors[1:]):
        assert 3.5 < e_big / e_small < 4.5, errors
    for e_big, e_small in zip(rot_errors, rot_errors[1:]):
        assert 3.5 < e_big / e_small < 4.5, rot_errors
    if moving:
        # The momentum pitfall: treating L about the world origin as the third row of M v is measurably wrong.
        m = handles.plant.CalcMassMatrix(gjm.context)
        naive = terms.ee_pose[3:] @ qd1 + gjm_jb(gjm) @ np.linalg.solve(m[:3, :3], ode.momentum)
        assert np.linalg.norm(naive - v_pred) > 20 * errors[-1]


def gjm_jb(gjm: Gjm) -> np.ndarray:
    """Translational EE Jacobian columns of the base at the evaluator's current configuration."""
    from pydrake.multibody.tree import JacobianWrtVariable

    j = gjm.plant.CalcJacobianTranslationalVelocity(gjm.context, JacobianWrtVariable.kV, gjm.handles.ee_frame,
                                                     np.zeros(3), gjm.plant.world_frame(), gjm.plant.world_frame())
    return j[:, :3]


def test_point_gjm_fast_path_equals_full_terms():
    handles = make_plant(named_configuration("spatial6"))
    gjm = Gjm(handles)
    q = np.linspace(-0.8, 0.9, 6)
    base = np.array([0.1, 0.2, -0.3])
    np.testing.assert_allclose(gjm.point_gjm(base, q), gjm.terms(base, q).ee_point, atol=1e-14)


def test_gjm_tends_to_fixed_base_jacobian_for_heavy_base():
    q = np.array([0.4, 1.2])
    base = np.array([0.2, -0.1, 0.7])
    gaps = []
    for mass in (1e3, 1e5, 1e7):
        params = named_configuration("case_study")
        params.base = replace(params.base, mass=mass, inertia_zz=mass * 0.02, inertia_xx=mass * 0.0175)
        gjm = Gjm(make_plant(params))
        fixed = gjm.fixed_base_point_jacobian(base, q)
        gaps.append(np.linalg.norm(gjm.point_gjm(base, q) - fixed) / np.linalg.norm(fixed))
    assert gaps[-1] < 1e-5
    assert 80 < gaps[0] / gaps[1] < 120 and 80 < gaps[1] / gaps[2] < 120, gaps
    # The real base is far from that limit: the GJM differs from the fixed-base Jacobian by tens of percent.
    gjm = Gjm(make_plant(named_configuration("case_study")))
    fixed = gjm.fixed_base_point_jacobian(base, q)
    assert np.linalg.norm(gjm.point_gjm(base, q) - fixed) / np.linalg.norm(fixed) > 0.05


def test_reaction_null_space_dimensions_and_base_stillness():
    handles = make_plant(named_configuration("spatial6"))
    gjm = Gjm(handles)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q = rng.uniform(-1.2, 1.2, 6)
        c = gjm.terms(np.zeros(3), q).base_coupling
        yaw = reaction_null_space(c, "yaw")
        pose = reaction_null_space(c, "pose")
        assert yaw.shape == (6, 5)
        assert pose.shape == (6, 3)
        assert np.abs(c[2] @ yaw).max() < 1e-12
        assert np.abs(c @ pose).max() < 1e-12


def test_first_rows_of_m_v_are_momentum_about_the_moving_base_origin():
    """docs/drake.md, "Momentum rows": row 3 of M v is the angular momentum about the base origin, not the world
    origin."""
    handles = make_plant(named_configuration("planar3"))
    plant = handles.plant
    ctx = plant.CreateDefaultContext()
    base = np.array([0.4, -0.3, 0.2])
    plant.SetPositions(ctx, handles.positions(base, np.array([0.3, 0.8, -0.5])))
    v = handles.velocities(np.array([0.1, 0.05, 0.3]), np.array([0.2, -0.4, 0.6]))
    plant.SetVelocities(ctx, v)
    mv = plant.CalcMassMatrix(ctx) @ v
    p_base = plant.EvalBodyPoseInWorld(ctx, handles.base_body).translation()
    h_base = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, p_base)
    h_origin = plant.CalcSpatialMomentumInWorldAboutPoint(ctx, np.zeros(3))
    np.testing.assert_allclose(mv[:2], h_base.translational()[:2], atol=1e-12)
    assert abs(mv[2] - h_base.rotational()[2]) < 1e-12
    assert abs(mv[2] - h_origin.rotational()[2]) > 1e-3
