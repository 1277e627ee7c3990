# Base reorientation by joint cycles: joints 1 and 3 of the case-study arm draw closed loops in joint space
# that turn the free base by 30 deg without thrusters, the joints ending where they started. The planner
# solves for the loop size and the number of loops (`idse plan scenarios/reorient_base.yaml --out DIR`
# previews them); by Green's theorem each loop turns the base by the curl of the reaction coupling integrated
# over the enclosed joint-space area.
name: reorient_base
config: case_study
trajectory:
  mode: reorient
  start_joints: {joint1: 0.0, joint3: 0.7853981633974483}   # 45 deg
  duration_s: 16.0
  timing: quintic
  reorient:
    yaw: 0.5235987755982988    # rad, 30 deg counter-clockwise
    shape: circle              # circle | square
    max_size: 0.8              # rad, largest circle radius
    speed_fraction: 0.5        # of the servo no-load speed, headroom for the joint controller
controller:
  scheme: firmware_pid
settle_s: 2.0
