# @package _global_
# The default CPU preset with empty-space skipping: the same MLPs, samples in empty cells not evaluated.
defaults:
  - override /model: fast
model:
  occupancy: true
