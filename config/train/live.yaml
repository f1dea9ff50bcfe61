# Live model (models/live.onnx): the default generator with its future bounded by construction.
#
#   gesture train DATA -o runs/live --config config/train/live.yaml --init-model models/default.onnx
#
# model.lookahead: 2 frames (133 ms) of future input; with the backward-delta MFCC this implies
# (64 ms window half), a frame is due 197 ms after its audio. Everything else is the default
# model's objective (config/train/default.yaml).
model:
  lookahead: 2
