# @package _global_
# Setting C: 8 epochs, batch 512, the same optimiser and schedule, 64 importance samples, 8 layers,
# position/direction frequencies 7/7.
defaults:
  - override /model: default
  - override /scheduler: step
model:
  field:
    pos_freqs: 7
    dir_freqs: 7
  n_fine: 64
  lr: 5.0e-4
data:
  batch_size: 512
epochs: 8
