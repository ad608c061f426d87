# The CPU preset and the default of `python train.py`: tuned for the best test PSNR within a few minutes
# on a 2-core CPU (docs/performance.md: Time to accuracy). Softplus density (as in mip-NeRF) keeps the
# coarse field from dying at this learning rate, which ReLU density did in 2 of 3 trial runs; its bias
# starts at -1 so that empty space starts nearly transparent.
field:
  _target_: nerf_lab.engine.fields.NeRFField
  depth: 3
  width: 128
  skips: []
  pos_freqs: 8
  dir_freqs: 4
  use_viewdirs: auto     # auto: off when the scene has no view-dependent effect; on for real data
  density_activation: softplus
  density_bias: -1.0
  fuse_linear_relu: true   # matmul + bias + ReLU as one oneDNN kernel on the CPU (nerf_lab/engine/fused.py)
# The coarse pass only has to find the surfaces for the importance samples: a smaller field does that,
# and the fine field gets most of the compute.
coarse_field:
  _target_: nerf_lab.engine.fields.NeRFField
  depth: 2
  width: 64
  skips: []
  pos_freqs: 8
  dir_freqs: 4
  use_viewdirs: ${model.field.use_viewdirs}
  density_activation: softplus
  density_bias: -1.0
  fuse_linear_relu: ${model.field.fuse_linear_relu}
fine_field: ${model.field}       # the fine pass's field: the model's main field
n_coarse: 32
n_fine: 32
lr: 5.0e-3
# The last interval ends at far (the background lies beyond it): a softplus density is never exactly 0, so
# with the paper's 1e10 last interval every ray is opaque, the background is painted by the colour head
# and opacity and depth maps say nothing (docs/startup.md: Start-up). Precrop (conf/data) is what prevents the collapse.
last_interval: far
micro_batch: 256
occupancy: false   # true: skip the samples in empty space (an occupancy grid over aabb; nerf_lab/engine/occupancy.py)
aabb: auto         # the scene's box [x_min, y_min, z_min, x_max, y_max, z_max]; auto: from the scene
