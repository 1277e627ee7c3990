# The paper's section 5 case study, written out (it is also the built-in default of `idse case-study`).
# PID joint control of joints 1 and 3 along a straight end-effector line in the XY plane; the other joints are
# locked fully extended; the base floats uncontrolled; all instrumentation on.
name: case_study
config: case_study
trajectory:
  mode: ee                 # Eq. 9: end-effector x, y with joints 1 and 3, base uncontrolled
  path:
    kind: line
    direction: [-0.866025403784, 0.5, 0.0]   # 150 deg from +x: the top of `idse plan --search`
    length: 0.7
  duration_s: 15.0
  start_joints: {joint1: 0.0, joint3: 0.7853981633974483}   # 45 deg
controller:
  scheme: firmware_pid     # the tuned PID loaded onto the servos as register values, as in the paper
settle_s: 2.0
seed: 0
