# The recipe of one training run. Groups are swapped from the command line (`model=small loss=huber`);
# the order of the defaults list decides who overrides whom: experiment and debug patch everything above.
defaults:
  - _self_
  - data: synthetic
  - preprocess: none
  - model: fast
  - loss: mse
  - scheduler: exponential
  - trainer: default
  - callbacks: default
  - distill: none
  - logger: csv
  - paths: default
  - hydra: default
  - experiment: null
  - hparams_search: null   # hparams_search=optuna: a search by Optuna (docs/scale-out.md: Scale-out)
  - debug: null

task_name: train
seed: 0
# seeds=K in a sweep of an experiment: every setting with seeds 0 ... K-1 (the report gives mean ± std)
seeds: 1
# torch threads of each run: auto gives each job of a parallel sweep its share of the cores (usable cores //
# hydra.launcher.n_jobs under joblib, cpus_per_task under submitit; nerf_lab/launchers.py) and leaves a
# single run torch's default (all cores); a whole number sets every run's; null never touches them
threads: auto
# A previous run's checkpoint (e.g. runs/<stamp>/checkpoints/last.ckpt): the run resumes at its step with
# that run's config; only value overrides (trainer.max_steps=...) given here are applied on top.
ckpt_path: null
# glibc malloc keeps freed activation blocks for reuse (+6-28% train rays/s here, docs/performance.md: Performance);
# allocator=null leaves malloc as it is.
allocator:
  _target_: nerf_lab.allocator.keep_freed_memory
  mmap_threshold_mb: 32
  trim_threshold_mb: 1024

# Adam; a model may set its own betas, epsilon and weight decay (model=hashgrid does, as Instant-NGP)
optimizer:
  _target_: nerf_lab.optim.adam
  _partial_: true
  lr: ${model.lr}
  betas: [0.9, "${oc.select:model.adam_beta2,0.999}"]
  eps: ${oc.select:model.adam_eps,1.0e-8}
  weight_decay: ${oc.select:model.weight_decay,0.0}

system:
  _target_: nerf_lab.system.NeRFSystem
  coarse_field: ${model.coarse_field}
  fine_field: ${model.fine_field}   # null: a coarse-only model (model=hashgrid)
  loss: ${loss}
  # the loss of the start-up's batches (data.precrop_steps): MSE, whose pull grows with the large early
  # residuals of the foreground; with Huber or SSIM from the first step a mostly empty scene collapses to its
  # background (docs/startup.md: Start-up). null: the run's loss from the first step
  startup_loss:
    _target_: nerf_lab.losses.MSELoss
  optimizer: ${optimizer}
  scheduler: ${scheduler}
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
  micro_batch: ${model.micro_batch}
  # torch.compile the fields (opt-in: docs/performance.md: Performance shows where it gains and where it loses)
  compile_fields: false
  # rays per render chunk: auto is 1024 on the CPU (as fast as 4096 here at under half the memory) and, on a
  # GPU, as many as a quarter of its free memory holds
  render_chunk: auto
  output_dir: ${paths.output_dir}
  turntable_frames: 24
  # LPIPS backbones for the test metrics, and optional weight files (docs/engine.md: Metrics)
  lpips_nets: [alex, vgg]
  lpips_weights:
    alex: null
    vgg: null
  scheduler_interval: step   # the lr scheduler steps after every step, or (epoch) after every epoch
  # a step with a non-finite loss or gradient is skipped (counted in cost.skipped_steps); this many in a
  # row stop the run, keeping the last good checkpoint (docs/reliability.md: Reliability and troubleshooting)
  max_skipped_in_row: 25
  # model.occupancy=true: samples in the empty cells of an occupancy grid over the scene's box are not
  # evaluated, in training and rendering (nerf_lab/occupancy.py, docs/performance.md: Accuracy per second)
  occupancy: ${model.occupancy}
  occupancy_grid:
    _target_: nerf_lab.occupancy.OccupancyGrid
    _partial_: true
    aabb: ${model.aabb}
    resolution: 64
    update_every: 16
    warmup_steps: 256
    # each visit multiplies a cell's value by this (nerfacc: 0.95, at a GPU's hundreds of steps a second);
    # 0.8 lets a cell the field has emptied drop within ~5 updates (80 steps), not ~21 (336 steps)
    decay: 0.8
    threshold: 0.01
