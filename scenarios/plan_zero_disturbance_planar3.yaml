# Zero-disturbance motion (reaction null space): planar3 arm (joints 1, 3, 5) moves the EE along a line while
# the base yaw stays still; EE x, y plus base yaw is a square 3 x 3 task.
config: planar3
trajectory:
  mode: zero_disturbance
  hold_base: yaw
  path: {kind: line, direction: [1.0, 0.5, 0.0], length: 0.15}
  duration_s: 10.0
  start_joints: {joint1: -0.44, joint3: -1.46, joint5: 1.29}
