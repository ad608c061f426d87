# @package _global_
# The voxel grid (model=voxels): no network, no occupancy grid.
defaults:
  - override /model: voxels
