# config/train/head.yaml with the channel mean (issue #28): each row's static MFCC lose the mean
# of the last 3 s of speech and gain the corpus mean (gesture_node/audio/channel_mean.py), so a
# telephone line or a microphone's colour no longer reads as a different voice:
#
#   gesture train DATA -o runs/cm --config config/train/channel_mean.yaml \
#       --init-model models/default.onnx
method: regression
model:
  prosody: true
  styles: [calm, energetic, left_handed, right_handed]
  energy: true
  channel_mean: true
loss:
  speed: 100.0
  head_speed: 50.0
  head_spread: 250.0
