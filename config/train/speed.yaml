# The paper's objective plus an L1 on the arm-speed profile (loss.speed in config/train/default.yaml).
#
#   gesture train DATA -o runs/speed --config config/train/speed.yaml --init-model models/default.onnx
#
# Position L1 charges a stroke that is on time but goes left where the teacher went right as much
# as one that is late; the teacher's directions and sizes are random, its timing follows the
# audio. The speed term charges only the timing and the amount of motion. 100 makes it about a
# third of the objective at the default model's error (0.4 m/s) on teacher motion of real speech.
loss:
  speed: 100.0
