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
tuning:
  # Joint 5 drives only links 5-6 (I_eff about 0.011 kg m^2): the MX-64's back-EMF damping alone overdamps it
  # (zeta about 2 at the resonance-limited Kp), so its step rises in about 0.4 s; the default 0.35 s rise and
  # 0.6 s settling cannot be met without exceeding the structural-resonance limit.
  criteria: {rise_time_s: 0.45, settling_time_s: 0.8}
