"""GjmPlanner: a discrete Drake LeafSystem that integrates the GJM task equations (Eq. 1, 4 or 9) on line.

State (three discrete groups): planned joint angles q, their rates qd, and the predicted base pose [x, y, yaw].
Each period it takes one RK4 step of the same task ODE as the offline planner (reference velocity plus the
spec's correction toward the reference position), so with the period equal to the spec's integration step it
reproduces ``Plan`` nodes to rounding. All outputs are state outputs: no direct feedthrough, no algebraic loops.

Timing: the update at t_k computes the plan at t_k+1, so over (t_k, t_k+1] the outputs hold the next setpoint;
a logger sampling at the planner period records the plan at its own sample times. After the path's duration the
state holds the final pose with zero rates.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from models.parameters import ArmParameters
from planning.planner import Planner, rk4_step
from planning.spec import TrajectorySpec


class GjmPlanner(LeafSystem):
    """Outputs ``q_ref`` and ``qd_ref`` (active joints, plant order), ``base_predicted`` [x, y, yaw] (state
    outputs) and ``ee_ref`` (the EE reference point at the current time; depends on time only). No inputs."""

    def __init__(self, params: ArmParameters, spec: TrajectorySpec, period: float = 0.01,
                 planner: Planner | None = None) -> None:
        super().__init__()
        planner = planner or Planner(params)
        self.joint_names = list(planner.joint_names)
        self._model, base0, q0 = planner.task_model(spec)
        self._n = len(q0)
        self._period = float(period)
        self._t_end = float(spec.duration_s)
        qd0, _, *_ = self._model.rates(0.0, q0, base0)
        self._q = self.DeclareDiscreteState(BasicVector(q0))
        self._qd = self.DeclareDiscreteState(BasicVector(qd0))
        self._base = self.DeclareDiscreteState(BasicVector(base0))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("q_ref", self._q)
        self.DeclareStateOutputPort("qd_ref", self._qd)
        self.DeclareStateOutputPort("base_predicted", self._base)
        self.DeclareVectorOutputPort("ee_ref", 3, self._calc_ee_ref, prerequisites_of_calc={self.time_ticket()})

    @property
    def period(self) -> float:
        return self._period

    def _calc_ee_ref(self, context: Context, output: BasicVector) -> None:
        """The EE reference point at the context time (depends on time only)."""
        output.SetFromVector(self._model.ee_ref.evaluate(context.get_time())[0])

    def _update(self, context: Context, state: DiscreteValues) -> None:
        """One RK4 step of the task ODE from the event time t to t + period."""
        t = context.get_time()
        q = context.get_discrete_state(self._q).get_value()
        base = context.get_discrete_state(self._base).get_value()
        if t >= self._t_end - 1e-9:
            state.get_mutable_vector(self._qd).SetFromVector(np.zeros(self._n))
            return
        h = min(self._period, self._t_end - t)
        x = rk4_step(self._model, t, np.concatenate([q, base]), h)
        qd, _, *_ = self._model.rates(t + h, x[:self._n], x[self._n:])
        if t + h >= self._t_end - 1e-9:
            qd = np.zeros(self._n)
        state.get_mutable_vector(self._q).SetFromVector(x[:self._n])
        state.get_mutable_vector(self._qd).SetFromVector(qd)
        state.get_mutable_vector(self._base).SetFromVector(x[self._n:])
