# The NeRF paper's model: 8x256 MLP, skip at layer 4, 10/4 frequencies, view directions, 64+128 samples.
field:
  _target_: nerf_lab.engine.fields.NeRFField
  depth: 8
  width: 256
  skips: [4]
  pos_freqs: 10
  dir_freqs: 4
  use_viewdirs: auto     # auto: off when the scene has no view-dependent effect; on for real data
  density_activation: relu
  density_bias: 0.0
  fuse_linear_relu: true   # matmul + bias + ReLU as one oneDNN kernel on the CPU (nerf_lab/engine/fused.py)
coarse_field: ${model.field}   # the coarse pass uses the same architecture
fine_field: ${model.field}       # the fine pass's field: the model's main field
n_coarse: 64
n_fine: 128
lr: 5.0e-4
last_interval: infinite   # the paper's 1e10 last interval; far: it ends at data.far
micro_batch: 128
occupancy: false   # true: skip the samples in empty space (an occupancy grid over aabb; nerf_lab/engine/occupancy.py)
aabb: auto         # the scene's box [x_min, y_min, z_min, x_max, y_max, z_max]; auto: from the scene
