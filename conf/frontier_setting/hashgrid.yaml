# @package _global_
# Instant-NGP's hash-grid field with its occupancy grid (model=hashgrid).
defaults:
  - override /model: hashgrid
