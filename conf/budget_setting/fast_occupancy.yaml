# @package _global_
# model=fast with empty-space skipping (model.occupancy=true) for the budget's wall-clock time.
defaults:
  - override /model: fast
model:
  occupancy: true
