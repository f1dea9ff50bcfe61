# The bundled default's recipe: the network also reads the 4 prosody channels
# (gesture_node.audio.prosody_features), trained without the adversarial term and with the
# arm-speed term (config/train/speed.yaml), fine-tuned from an MFCC-only model:
#
#   gesture train DATA -o runs/prosody --config config/train/prosody.yaml --init-model OLD.onnx
#
# The first convolution gets zero weights on the new channels (unet.with_prosody), so training
# starts from what the MFCC-only model did. A model that already reads them keeps them.
method: regression
model:
  prosody: true
loss:
  speed: 100.0
