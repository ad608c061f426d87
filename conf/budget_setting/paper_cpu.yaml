# @package _global_
# The paper's 8x256 field at CPU scale (32+32 samples, 256-ray batches) for the budget's wall-clock time.
defaults:
  - override /model: default
model:
  n_coarse: 32
  n_fine: 32
  micro_batch: 128
data:
  batch_size: 256
