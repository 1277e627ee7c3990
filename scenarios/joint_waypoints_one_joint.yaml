# A joint-level profile on a one-joint arm: joint 1 (at the base centre) swings out and back, the other joints
# locked fully extended by params/one_joint.yaml. The plan prescribes the joint; the base counter-rotates by
# momentum conservation (the free base, uncontrolled) and the end-effector path follows from both.
name: joint_waypoints_one_joint
config: spatial6
params_file: params/one_joint.yaml
trajectory:
  mode: joint
  start_joints: {joint1: 0.0}
  joint_waypoints:                 # rad, visited in order after start_joints
    - {joint1: 0.8}
    - {joint1: -0.4}
    - {joint1: 0.0}
  duration_s: 8.0                  # split over the segments in proportion to their travel (0.8, 1.2, 0.4 rad)
  timing: quintic
controller:
  scheme: firmware_pid
settle_s: 1.0
