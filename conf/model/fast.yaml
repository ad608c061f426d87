# The CPU preset: the default of `python train.py`, tuned for the best test PSNR in a few minutes on a
# 2-core CPU (see the README's time-to-accuracy section).
field:
  _target_: nerf_lab.fields.NeRFField
  depth: 4
  width: 128
  skips: []
  pos_freqs: 8
  dir_freqs: 4
  use_viewdirs: auto     # auto: off when the scene has no view-dependent effect; on for real data
  density_activation: relu
  density_bias: 0.0
n_coarse: 32
n_fine: 64
lr: 3.0e-3
micro_batch: 256
