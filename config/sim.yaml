# Graph config: a simulated robot (sim_robot, urdf/social_robot.urdf) gesturing to speech.
#
#   gesture run sim                          # speaks the sentence below (espeak-ng)
#   gesture run sim --audio speech.wav       # a file; --bag B: rosbag2 audio; --say TEXT
#   gesture run sim --mic                    # live microphone (the gesture node goes live)
#   ros2 launch gesture_node sim_playback.launch.py file:=speech.wav    # the same, via launch
#
# Format (gesture_node/ros/run.py): a ROS 2 params file. gesture_run lists the nodes (ROS node
# names) and the per-node params files (config/NODE.yaml) this file builds on; each node block
# below overrides those for this graph. `ros2 launch` passes the same files to every node.
gesture_run:
  ros__parameters:
    nodes: [audio_player, gesture, retarget, sim_robot]
    params_files: [audio_player.yaml, microphone.yaml, gesture.yaml, retarget.yaml,
                   sim_robot.yaml]

/**/audio_player:
  ros__parameters:
    say: Hello! I am a robot, and I move my arms and my head when I talk.
    # Scheduled mode needs each frame's future audio (the model's scheduled lookahead, from its
    # card) before its stamp: lead_s is that lookahead + the 0.2 s target + room for a stalled
    # process (see bench.yaml).
    lead_s: 6.5

/**/gesture:
  ros__parameters:
    mode: scheduled           # audio known ahead: frames equal the offline generator's

/**/retarget:
  ros__parameters:
    joint_map: social_robot

/**/sim_robot:
  ros__parameters:
    joint_map: social_robot
