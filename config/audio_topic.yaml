# Parameters of the audio_topic node (ros2 run gesture_node audio_topic --ros-args
# --params-file config/audio_topic.yaml). Values here are the node's defaults.
/**/audio_topic:
  ros__parameters:
    stamped: false           # true: audio_stamped (AudioDataStamped) instead of audio (AudioData)
    coding_format: ''        # format until an AudioInfo arrives: wave or mp3 ('' = wait for one)
    sample_format: S16LE     # assumed with coding_format wave ...
    channels: 1              # ... averaged to mono
    sample_rate: 16000       # ... resampled to 16 kHz
    gain_db: 0.0             # fixed gain
    vad_threshold_db: -40.0  # voice activity threshold, dBFS of 20 ms frames
    gap_s: 0.5               # no audio this long (or a stamp this far off) ends an utterance
    deltas: auto             # MFCC deltas: backward (live model), centered (offline model),
                             # auto = those of the live gesture node's bundled model
    features: auto           # rows: mfcc, or mfcc+prosody (a live model that reads the live
                             # prosody channels); auto = what the bundled live model reads
    frame_id: audio
