# The bundled default's recipe since the head terms (issue #28): the style / energy default
# (config/train/styles.yaml) fine-tuned with two head terms beside the arm-speed term, so that
# the student keeps more of the teacher's nods and turns than position L1 leaves it:
#
#   gesture train DATA -o runs/head --config config/train/head.yaml --init-model models/default.onnx
#
# head_speed: L1 of the head's angular-speed profile (when it nods and turns, not which way);
# head_spread: L1 of each window's head-pose standard deviation per axis (how far it turns).
method: regression
model:
  prosody: true
  styles: [calm, energetic, left_handed, right_handed]
  energy: true
loss:
  speed: 100.0
  head_speed: 50.0
  head_spread: 250.0
