# @package _global_
# Setting B: 8 epochs, batch 512, the same optimiser and schedule, 64 importance samples, 4 layers, 10/4.
defaults:
  - override /model: default
  - override /scheduler: step
model:
  field:
    depth: 4
    skips: []
  n_fine: 64
  lr: 5.0e-4
data:
  batch_size: 512
epochs: 8
