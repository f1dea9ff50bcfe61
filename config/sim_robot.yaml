# sim_robot node (gesture_node/ros/nodes/sim_robot.py): URDF robot with servo dynamics.
/**/sim_robot:
  ros__parameters:
    joint_map: social_robot         # its URDF and rest pose; '' with robot_description_file
    robot_description_file: ''      # URDF to simulate ('' = the joint map's robot)
    rate_hz: 100.0                  # simulation and joint_states rate
    max_acceleration: 50.0          # servo acceleration of every joint (rad/s^2)
    lag_s: 0.02                     # servo tracking lag (first-order time constant, s)
