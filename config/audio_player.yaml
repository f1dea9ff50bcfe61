# Parameters of the audio_player node (ros2 run gesture_node audio_player --ros-args
# --params-file config/audio_player.yaml -p file:=speech.wav). Values here are the defaults;
# set exactly one of file, say and bag.
/**/audio_player:
  ros__parameters:
    file: ''                 # WAV/FLAC/OGG/MP3
    say: ''                  # text for espeak-ng
    voice: en-us
    bag: ''                  # rosbag2 folder with audio_common AudioData(Stamped)
    bag_topic: ''            # empty: the bag's only audio topic
    bag_sample_rate: 0       # for bags without an AudioInfo topic (0: from AudioInfo)
    bag_channels: 0
    bag_sample_format: ''    # S16LE, F32LE, ...
    bag_coding: ''           # wave or mp3
    play_audio: false        # play through the sound card, in sync with the stamps
    audio_device: ''
    rate: 1.0                # playback speed
    loop: false
    # MFCC published this far ahead of its stamp: a scheduled gesture node needs the model's
    # scheduled lookahead (receptive field + centred smoothing, from its card), the rest is its
    # frames' lead (target >= 0.2 s, and room for scheduling stalls of a loaded machine)
    lead_s: 6.5
    publish_clock: false     # /clock from the audio clock (for use_sim_time graphs)
    start_delay_s: 0.5       # audio time 0 = start (subscribers there) + this
    # Start once audio/mfcc has this many subscribers (matched for 0.3 s), at most after the
    # timeout: under ros2 launch the gesture node is discovered some time after start-up.
    wait_for_subscribers: 1  # 0: start at once
    wait_for_subscribers_timeout_s: 10.0
    frame_id: audio
    # Rows: mfcc (28 columns), mfcc+prosody (+ the 4 prosody channels), or auto = what the
    # bundled scheduled model (models/default.onnx) reads. ros2 launch / gesture run set it
    # from the card of the model they give the gesture node.
    features: auto
