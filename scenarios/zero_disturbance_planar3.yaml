# Zero-disturbance motion (paper section 4): the end-effector moves 20 cm toward the base while the base
# orientation stays still, through the reaction null space of the planar three-joint arm (joints 1, 3, 5).
name: zero_disturbance_planar3
config: planar3
trajectory:
  mode: zero_disturbance
  hold_base: yaw
  path: {kind: line, direction: [-1.0, 0.0, 0.0], length: 0.2}
  duration_s: 10.0
  start_joints: {joint3: 0.8, joint5: -0.8}
controller:
  scheme: firmware_pid
settle_s: 1.0
