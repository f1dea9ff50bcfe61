# Parameters of the microphone node (ros2 run gesture_node microphone --ros-args
# --params-file config/microphone.yaml). Values here are the node's defaults.
/**/microphone:
  ros__parameters:
    device: ''               # PortAudio input: name, index or '' (default); 'pulse' = PulseAudio
    sample_rate: 48000       # capture rate (Hz), resampled to 16 kHz
    channels: 1              # averaged to mono
    block_ms: 20.0           # capture block
    latency_ms: 60.0         # PortAudio's input latency (the capture buffer)
    gain_db: 0.0             # fixed gain
    agc: false               # slow running loudness normaliser (speech level towards -20 dBFS)
    vad_threshold_db: -40.0  # voice activity threshold, dBFS of 20 ms frames
    reconnect_s: 1.0         # first retry after the device is lost, doubling ...
    reconnect_max_s: 8.0     # ... up to this
    stall_s: 1.0             # no audio for this long = device lost
    deltas: auto             # MFCC deltas: backward (live model), centered (offline model),
                             # auto = those of the live gesture node's bundled model
    features: auto           # rows: mfcc, or mfcc+prosody (a live model that reads the live
                             # prosody channels); auto = what the bundled live model reads
    frame_id: microphone
