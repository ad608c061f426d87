# A dense voxel grid and nothing else (DVGO, Sun et al. 2022; Plenoxels, Fridovich-Keil et al. 2022): each
# sample's log-density and colour are read from the 8 vertices of its cell on two summed levels
# (nerf_lab/engine/voxels.py), no MLP; one field, no fine pass, no occupancy grid. Made for a
# forward-facing capture in NDC, whose box is [-1, 1]^3 with the image across x and y: the fine level has
# about half the image's pixels across, and fewer vertices in depth (NDC's z is disparity).
defaults:
  - override /optimizer@_global_.optimizer: instant_ngp
field:
  _target_: nerf_lab.engine.fields.VoxelGridField
  aabb: ${model.aabb}
  levels: [[64, 48, 32], [256, 192, 64]]   # [nx, ny, nz] vertices per level, summed
  sh_degree: 0          # the colour's spherical harmonics of the view direction (0: none)
  use_viewdirs: auto
  density_bias: -2.0
  tv_weight: 0.0        # Plenoxels' total variation on the grid, over tv_vertices random vertices a step
  tv_vertices: 65536
coarse_field: ${model.field}
fine_field: null
n_coarse: 64
n_fine: 0
lr: 0.1
last_interval: far   # the background lies beyond the box (in NDC the last interval reaches infinity)
micro_batch: 4096
# no occupancy grid: a cell it marks empty gets no samples, so a grid vertex there never gets a gradient and
# the cell can never fill (the hash grid's shared table and MLP can): on fern, with the start-up's central
# crop, everything outside the crop went black for good; the grid is cheap to evaluate anyway
occupancy: false
aabb: auto
