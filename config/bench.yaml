# Graph config of the ROS 2 graph benchmark (gesture_node/bench/ros_graph.py, part of `gesture bench`):
# the audio source and the gesture node, nothing downstream.
#
#   gesture run bench --mic                    # live: microphone -> gesture (latency, CPU)
#   gesture run bench --audio speech.wav       # scheduled: audio_player, looping -> gesture
#
# The benchmark runs each in its own process and measures it from another one.
gesture_run:
  ros__parameters:
    nodes: [microphone, gesture]
    params_files: [microphone.yaml, audio_player.yaml, gesture.yaml]

/**/audio_player:
  ros__parameters:
    loop: true                # one endless utterance: every 15 Hz stamp is expected
    # Scheduled mode needs each frame's future audio (the model's scheduled lookahead, from its
    # card) before its stamp; lead_s is that lookahead + the 0.2 s target + room for stalls of
    # a loaded machine.
    lead_s: 6.5
