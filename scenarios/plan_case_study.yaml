# The paper's case study (section 5, Eq. 9): EE straight line with joints 1 and 3, base uncontrolled.
# Same as `idse plan` without a scenario; the line is the top of the stated search (`idse plan --search`).
config: case_study
trajectory:
  mode: ee
  path:
    kind: line
    direction: [-0.866025403784, 0.5, 0.0]   # 150 deg from world +x
    length: 0.7                              # m
  duration_s: 15.0
  timing: quintic
  start_joints: {joint1: 0.0, joint3: 0.785398163397}   # rad (joint 3 at 45 deg)
  start_base: [0.0, 0.0, 0.0]
  sample_period_s: 0.001
