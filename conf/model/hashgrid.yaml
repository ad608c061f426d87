# Instant-NGP's NeRF (Müller et al. 2022): a multiresolution hash encoding with a one-hidden-layer density
# MLP and a two-hidden-layer colour MLP fed the spherical harmonics of the view direction, one field and no
# fine pass, an occupancy grid skipping empty space. Sized for a CPU: 8 levels of 4 features (the paper's 16 of
# 2: the same 32 encoded values from half the corner gathers, 2.2x faster forward + backward here), 2^16
# entries per level (the paper's NeRF: 2^19), a finest level of 256 (for working resolutions of 100-400
# pixels; at 64x64 a finest level of 64 overfits less: glossy in 10 minutes, 28.01 dB at 64 (three seeds) against
# 26.60 at 128 and 26.69 at 256 (one each); docs/performance.md: Accuracy per second), 128 samples per ray (mic
# at 100x100 in 3 minutes: 29.94 dB at 64 samples, 32.92 at 128, 33.64 at 256, whose 800x800 render took 6.4 s
# against 3.0; docs/performance.md: The hash grid, fourth round). The paper's: model.field.n_levels=16
# model.field.n_features=2 model.field.log2_table_size=19 model.field.max_resolution=2048
defaults:
  - override /optimizer@_global_.optimizer: instant_ngp
field:
  _target_: nerf_lab.engine.fields.HashGridField
  aabb: ${model.aabb}
  n_levels: 8
  n_features: 4
  log2_table_size: 16
  base_resolution: 16
  max_resolution: 256
  width: 64
  geo_features: 15
  color_layers: 2
  color_width: 64
  use_viewdirs: auto     # auto: off when the scene has no view-dependent effect; on for real data
  density_bias: 0.0
  method: index_select   # how the eager encoding gathers the table (nerf_lab/engine/hashgrid.py; the bench times both)
  compile: auto          # torch.compile the encoding where a C++ compiler is found and NERF_LAB_COMPILE is not 0 (5x faster forward + backward here; docs/performance.md)
  fuse_linear_relu: true
coarse_field: ${model.field}   # the one field renders: there is no fine pass
fine_field: null
n_coarse: 128
n_fine: 0
lr: 1.0e-2   # with the paper's Adam (defaults: optimizer=instant_ngp)
last_interval: far   # the background lies beyond the box
# the whole batch at once: the table's gradient is zero-filled and added in full once per micro-batch, so at 256
# the step spent more time on that than on the MLPs (bench step, one thread, AMD EPYC: ~10k rays/s at 256,
# ~21k at 1024); with a grid the kept samples are few
micro_batch: 1024
occupancy: true    # skip the samples in empty space (nerf_lab/engine/occupancy.py)
aabb: auto         # the scene's box [x_min, y_min, z_min, x_max, y_max, z_max]; auto: from the scene
