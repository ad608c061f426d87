# @package _global_
# A cheap, strong teacher: the hash-grid field (model=hashgrid, its occupancy grid skipping empty space in
# training and in the teacher pass), trained for 10N steps.
defaults:
  - override /model: hashgrid
trainer:
  max_steps: ${grid.N10}
