# Robustness of the case study's firmware PID to base force pulses and joint torque noise (paper section 4).
# `idse campaign scenarios/campaign_disturbance.yaml --out out/campaign_disturbance --workers 2`
name: disturbance_sweep
scenario: case_study.yaml
overrides: [duration_s=6.0]
factors:
  - path: disturbances.base_force_n      # N, a 0.2 s pulse at t = 1 s in a random direction per trial
    levels: [0.0, 0.5, 1.0, 2.0]
trials_per_level: 10
seed: 1
metrics: [tracking_ee_m_rms, tracking_joint_deg_rms, power_mean_w, chattering_power_w]
