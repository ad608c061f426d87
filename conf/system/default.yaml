# The LightningModule (nerf_lab/training/system.py): the step mechanics, optimiser and schedule, and how it tests;
# its model (nerf_lab/engine/model.py) the fields, sampling, losses and metrics. Each value points at the group
# that owns it (model, loss, data, ...).
_target_: nerf_lab.training.system.NeRFSystem
model:
  _target_: nerf_lab.engine.model.NeRFModel
  coarse_field: ${model.coarse_field}
  fine_field: ${model.fine_field}   # null: a coarse-only model (model=hashgrid)
  loss: ${loss}
  # the loss of the start-up's batches (data.precrop_steps): MSE, whose pull grows with the large early
  # residuals of the foreground; with Huber or SSIM from the first step a mostly empty scene collapses to its
  # background (docs/startup.md: Start-up). null: the run's loss from the first step
  startup_loss:
    _target_: nerf_lab.engine.losses.MSELoss
  n_coarse: ${model.n_coarse}
  n_fine: ${model.n_fine}
  near: ${data.near}
  far: ${data.far}
  # a forward-facing capture's NDC (data.ndc=auto: on for LLFF's forward-facing scenes); null: world space
  ndc: ${oc.select:data.ndc,null}
  # an unbounded 360° capture (data.contraction=auto: on for one): lin-disparity samples, mip-NeRF 360's contraction
  contract: ${oc.select:data.contraction,false}
  last_interval: ${model.last_interval}
  background: ${data.background}
  loss_weights:
    coarse: 1.0
    fine: 1.0
  # rays per render chunk: auto is 1024 on the CPU (as fast as 4096 here at under half the memory) and, on a
  # GPU, as many as a quarter of its free memory holds
  render_chunk: auto
  # LPIPS backbones for the test metrics, and optional weight files (docs/engine.md: Metrics)
  lpips_nets: [alex, vgg]
  lpips_weights:
    alex: null
    vgg: null
  # model.occupancy=true: samples in the empty cells of an occupancy grid over the scene's box are not
  # evaluated, in training and rendering (nerf_lab/engine/occupancy.py, docs/performance.md: Accuracy per second)
  occupancy: ${model.occupancy}
  occupancy_grid:
    _target_: nerf_lab.engine.occupancy.OccupancyGrid
    _partial_: true
    aabb: ${model.aabb}
    resolution: 64
    update_every: 16
    warmup_steps: 256
    # each visit multiplies a cell's value by this (nerfacc: 0.95, at a GPU's hundreds of steps a second);
    # 0.8 lets a cell the field has emptied drop within ~5 updates (80 steps), not ~21 (336 steps)
    decay: 0.8
    threshold: 0.01
    # test every sample of a batch's rays in one compiled loop where a C++ compiler is found (5x faster here)
    compile: auto
optimizer: ${optimizer}
scheduler: ${scheduler}
micro_batch: ${model.micro_batch}
# at most this many field evaluations a pass (one process): fewer rays a micro-batch while an occupancy grid still
# keeps most samples (its first steps), so that memory stays as at the sparse steps; null: micro_batch rays always
micro_batch_samples: 65536
# torch.compile the fields (opt-in: docs/performance.md: Performance shows where it gains and where it loses)
compile_fields: false
output_dir: ${paths.output_dir}
# the test pass's turntable: turntable.gif and turntable.mp4 (H.264) of the same frames; 0 writes neither
turntable_frames: 24
video_fps: 24       # turntable.mp4's frames per second (> 0)
video_quality: 8    # turntable.mp4's quality on imageio's 0-10 scale (10 best; 8 is libx264's crf 10)
scheduler_interval: step   # the lr scheduler steps after every step, or (epoch) after every epoch
# a step with a non-finite loss or gradient is skipped (counted in cost.skipped_steps); this many in a
# row stop the run, keeping the last good checkpoint (docs/reliability.md: Reliability and troubleshooting)
max_skipped_in_row: 25
