# Graph config: the Dynamixel robot (urdf/social_robot.urdf, Protocol 2.0 X-series servos).
#
#   gesture run dynamixel --audio speech.wav --set dynamixel_driver.port=/dev/ttyUSB0
#   gesture run dynamixel --mic
#   ros2 launch gesture_node dynamixel.launch.py port:=/dev/ttyUSB0 baud_rate:=1000000
#
# Without hardware: `gesture emulate dynamixel --joint-map social_robot` prints a port.
# Format: see config/sim.yaml and gesture_node/ros/run.py. Torque goes off when the run ends.
gesture_run:
  ros__parameters:
    nodes: [audio_player, gesture, retarget, dynamixel_driver]
    params_files: [audio_player.yaml, microphone.yaml, gesture.yaml, retarget.yaml,
                   dynamixel_driver.yaml]

/**/audio_player:
  ros__parameters:
    say: Hello! I am a robot, and I move my arms and my head when I talk.
    lead_s: 6.5               # scheduled mode: the model's lookahead + a margin, see sim.yaml

/**/gesture:
  ros__parameters:
    mode: scheduled

/**/retarget:
  ros__parameters:
    joint_map: social_robot

/**/dynamixel_driver:
  ros__parameters:
    joint_map: social_robot
    port: /dev/ttyUSB0
    baud_rate: 1000000
