# @package _global_
# model=hashgrid (the hash-grid field with its occupancy grid) for the budget's wall-clock time.
defaults:
  - override /model: hashgrid
