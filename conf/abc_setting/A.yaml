# @package _global_
# Setting A of the seed homework: 16 epochs, batch 1024, Adam lr 5e-4 with a step schedule (x0.5 per epoch),
# 64 importance samples, 8 layers (x256, skip at 4), position/direction frequencies 10/4.
defaults:
  - override /model: default
  - override /scheduler: step
model:
  n_fine: 64
  lr: 5.0e-4
data:
  batch_size: 1024
epochs: 16
