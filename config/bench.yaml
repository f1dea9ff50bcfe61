# Graph config of the ROS 2 graph benchmark (gesture_node/graph_bench.py, part of `gesture bench`):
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
    # Scheduled mode needs each frame's future audio (receptive field 66 frames + 5 of
    # centred smoothing = 4.73 s) before its stamp; 6.5 s ahead leaves the frames 1.77 s: the
    # 0.2 s target + 1.57 s for stalls of a loaded machine (5.5 s left 0.77 s, and a 1 s stall
    # made frames 0.25 s late).
    lead_s: 6.5
