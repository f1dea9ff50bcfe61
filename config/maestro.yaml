# Graph config: the hobby-servo robot (urdf/small_servo_robot.urdf) on a Pololu Maestro.
#
#   gesture run maestro --audio speech.wav --set servo_controller.port=/dev/ttyACM0
#   gesture run maestro --mic
#
# Without hardware: `gesture emulate maestro` prints a port (a 12-channel Mini Maestro; the
# robot uses channels 0-6). Format: see config/sim.yaml and gesture_node/ros/run.py. The servos go
# limp when the run ends.
gesture_run:
  ros__parameters:
    nodes: [audio_player, gesture, retarget, servo_controller]
    params_files: [audio_player.yaml, microphone.yaml, gesture.yaml, retarget.yaml,
                   servo_controller.yaml]

/**/audio_player:
  ros__parameters:
    say: Hello! I am a robot, and I move my arms and my head when I talk.
    lead_s: 6.5               # scheduled mode: the model's lookahead + a margin, see sim.yaml

/**/gesture:
  ros__parameters:
    mode: scheduled

/**/retarget:
  ros__parameters:
    joint_map: small_servo_robot

/**/servo_controller:
  ros__parameters:
    joint_map: small_servo_robot
    port: /dev/ttyACM0
