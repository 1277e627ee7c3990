# Scheme comparison (paper section 4): the firmware PID against the PC-side digital PID, each run 8 times under
# randomized joint torque noise, compared on tracking, power and computation time with the Eq. 7-8 test.
name: scheme_comparison
scenario: case_study.yaml
overrides: [duration_s=6.0, disturbances.enabled=true, disturbances.joint_torque_noise_nm=0.05]
schemes: [firmware_pid, digital_pid]
trials_per_level: 8
seed: 2
metrics: [tracking_ee_m_rms, tracking_joint_deg_rms, power_mean_w, controller_step_time_median_s]
tolerances: {tracking_ee_m_rms: 0.0005}
