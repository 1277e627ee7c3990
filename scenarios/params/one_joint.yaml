# Parameter file: only joint 1 active; joints 2-6 locked fully extended (welded in the model).
# Used by ../joint_waypoints_one_joint.yaml; any field of models/parameters.py may be overridden here.
locked:
  - {name: joint2, angle: 0.0}
  - {name: joint3, angle: 0.0}
  - {name: joint4, angle: 0.0}
  - {name: joint5, angle: 0.0}
  - {name: joint6, angle: 0.0}
