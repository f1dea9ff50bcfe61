# Training config of `gesture train DATA -o RUN` (the built-in defaults: gesture_node/train/config.py
# DEFAULTS holds the same values, and a test checks that they agree). A config passed with
# --config only needs the keys it changes; an unknown key is an error.

# paper (Habibie et al. 2021: U-Net + audio-and-pose GAN) | regression (same generator, no GAN)
# | lstm (Shlizerman et al. 2018 style) | velocity_gan (Ginosar et al. 2019 style)
method: paper

model:                      # U-Net generator and discriminator channel widths (model.ModelConfig)
  encoder_widths: [64, 64, 128, 128, 192, 192, 256, 256]
  decoder_widths: [192, 192, 128, 128, 96, 96, 64]
  discriminator_widths: [64, 64, 128, 128, 256, 256]
  out_kernel: 1
  lookahead: -1             # -1: the paper's symmetric U-Net; 0..3: a live model that sees only
                            # this many frames of future input (config/train/live.yaml)
  prosody: false            # true: the network also reads the 4 prosody channels (syllable
                            # onsets, emphasis, speech; gesture_node.audio.prosody_features)
  styles: []                # conditioning: one constant one-hot input channel per teacher style
                            # (the clip's meta style; config/train/styles.yaml)
  energy: false             # true: one more channel, the clip's teacher energy (0..2)
  channel_mean: false       # true: each row's static MFCC moved by the mean of the 3 s
                            # before it (a microphone's or a phone line's colour;
                            # config/train/channel_mean.yaml)

lstm:                       # method lstm only: one LSTM + linear layer per modality
  hidden: 200
  layers: 1
  delay: 6                  # frames of future speech each output frame hears (0.4 s)

data:
  window: 64                # frames per training window (the paper's ~4.3 s)
  stride: 8                 # frames between training windows
  val_stride: 32            # frames between validation windows
  val: 0.1                  # fractions of the frames held out (by clip, else in time)
  test: 0.1
  split_seed: 0
  min_coverage: 0.5         # drop windows where no part's mean confidence reaches this
  teacher_model: ''         # distillation: a model (file, or a bundled name such as
                            # default.onnx) whose offline output on each clip's audio replaces
                            # the clip's motion as the target ('' = the clips' own motion)

loss:
  # physical: errors in the data's units (metres, radians, blendshape weights), where the
  # paper's weights belong; normalised: errors in standard deviations (retune the weights).
  units: physical
  face: 0.37                # L2
  body: 600.0               # L1 (13 keypoints + head rotation)
  hands: 840.0              # L1
  adversarial: 5.0          # BCE GAN loss of the generator (paper and velocity_gan only)
  speed: 0.0                # L1 of the arm-speed profile (m/s, mean of the 6 arm joints and
                            # 42 hand keypoints per frame step): when the arms move, not where
                            # to; 0 = the paper's objective (config/train/speed.yaml)
  motion: 0.0               # L1 of each window's mean arm speed (m/s): how much the arms
                            # move, whenever they do; 0 = the paper's objective
  head_speed: 0.0           # L1 of the head's angular-speed profile (rad/s): when it nods
                            # and turns, not which way; 0 = the paper's objective
  head_spread: 0.0          # L1 of each window's head-pose spread (std per axis, rad): how
                            # far it turns from its mean pose, whichever way

optimizer:                  # Adam for generator and discriminator
  lr: 0.0005
  betas: [0.5, 0.999]       # the usual GAN setting (the paper gives lr only)
  batch_size: 25

iterations: 20000
seed: 0
log_every: 10               # log.csv / TensorBoard / progress bar
validate_every: 500
checkpoint_every: 500       # checkpoints/last.pt (also at the end and on SIGINT / SIGTERM)
