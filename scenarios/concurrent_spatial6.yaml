# Concurrent base-arm motion control (paper Eq. 4) with all six joints: the end-effector point moves 10 cm along
# -x in the plane while the base translates 1 cm along +y and turns 0.1 rad.
# The end-effector point lies on joint 6's axis, so joint 6 cannot move it: the task is EE x, y plus base x, y,
# yaw (five rows, six joints, resolved by the GJM pseudo-inverse). The base-translation rows are small by nature
# (the base moves by the arm's mass ratio times a lever arm, a few cm per rad), hence the lower singularity
# threshold of this scenario.
name: concurrent_spatial6
config: spatial6
trajectory:
  mode: concurrent
  ee_task: xy
  path: {kind: line, direction: [-1.0, 0.0, 0.0], length: 0.1}
  duration_s: 10.0
  start_joints: {joint2: -0.6, joint3: 1.4, joint4: 0.5, joint5: -1.0}   # arm raised: the EE stays 0.5 m above the table
  base: {displacement: [0.0, 0.01], rotation: 0.1}
  preview: {singular_threshold: 0.005}
controller:
  # Model-based torque control (the servos in torque mode): out of the plane, gravity loads joints 2 and 4,
  # which a PID only removes through its slow integral (several degrees of sag on joint 2 here).
  scheme: computed_torque
settle_s: 1.0
