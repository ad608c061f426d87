# A small model: 2 layers x 128, no skip.
field:
  _target_: nerf_lab.engine.fields.NeRFField
  depth: 2
  width: 128
  skips: []
  pos_freqs: 10
  dir_freqs: 4
  use_viewdirs: auto     # auto: off when the scene has no view-dependent effect; on for real data
  density_activation: relu
  density_bias: 0.0
  fuse_linear_relu: true   # matmul + bias + ReLU as one oneDNN kernel on the CPU (nerf_lab/engine/fused.py)
coarse_field: ${model.field}   # the coarse pass uses the same architecture
fine_field: ${model.field}       # the fine pass's field: the model's main field
n_coarse: 32
n_fine: 32
lr: 2.0e-3
last_interval: infinite   # the paper's 1e10 last interval; far: it ends at data.far
micro_batch: 256
occupancy: false   # true: skip the samples in empty space (an occupancy grid over aabb; nerf_lab/engine/occupancy.py)
aabb: auto         # the scene's box [x_min, y_min, z_min, x_max, y_max, z_max]; auto: from the scene
