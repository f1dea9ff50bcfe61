# Live model (models/live.onnx): the default generator with its future bounded by construction,
# distilled from the default model.
#
#   gesture train DATA -o runs/live --config config/train/live.yaml --init-model models/live.onnx
#
# model.lookahead: 2 frames (133 ms) of future input; with the backward-delta MFCC this implies
# (64 ms window half), a frame is due 197 ms after its audio.
# data.teacher_model: the targets are the default model's offline output on each clip's audio,
# not the clips' own motion: the live model learns to do what the default does, with 133 ms of
# future instead of 4.4 s. Everything else is the default objective (config/train/default.yaml).
model:
  lookahead: 2
data:
  teacher_model: default.onnx
