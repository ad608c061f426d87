hydra:
  run:
    dir: runs/${now:%Y-%m-%d_%H-%M-%S_%f}
  sweep:
    dir: multiruns/frontier/fern_40min
    subdir: ${hydra.runtime.choices.frontier_setting}_${nerf_lab.seconds_label:${grid.budget}}_s${seed}
  launcher:
    _target_: hydra._internal.core_plugins.basic_launcher.BasicLauncher
  sweeper:
    _target_: hydra._internal.core_plugins.basic_sweeper.BasicSweeper
    max_batch_size: null
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      frontier_setting: mlp,mlp_occupancy,hashgrid
      grid.budget: ${grid.frontier_budgets}
  help:
    app_name: ${hydra.job.name}
    header: '${hydra.help.app_name} is powered by Hydra.

      '
    footer: 'Powered by Hydra (https://hydra.cc)

      Use --hydra-help to view Hydra specific help

      '
    template: '${hydra.help.header}

      == Configuration groups ==

      Compose your configuration from those groups (group=option)


      $APP_CONFIG_GROUPS


      == Config ==

      Override anything in the config (foo.bar=value)


      $CONFIG


      ${hydra.help.footer}

      '
  hydra_help:
    template: 'Hydra (${hydra.runtime.version})

      See https://hydra.cc for more info.


      == Flags ==

      $FLAGS_HELP


      == Configuration groups ==

      Compose your configuration from those groups (For example, append hydra/job_logging=disabled
      to command line)


      $HYDRA_CONFIG_GROUPS


      Use ''--cfg hydra'' to Show the Hydra config.

      '
    hydra_help: ???
  hydra_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][HYDRA] %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
    root:
      level: INFO
      handlers:
      - console
    loggers:
      logging_example:
        level: DEBUG
    disable_existing_loggers: false
  job_logging:
    version: 1
    formatters:
      simple:
        format: '[%(asctime)s][%(name)s][%(levelname)s] - %(message)s'
    handlers:
      console:
        class: logging.StreamHandler
        formatter: simple
        stream: ext://sys.stdout
      file:
        class: logging.FileHandler
        formatter: simple
        filename: ${hydra.runtime.output_dir}/${hydra.job.name}.log
    root:
      level: INFO
      handlers:
      - console
      - file
    disable_existing_loggers: false
  env: {}
  mode: MULTIRUN
  searchpath: []
  callbacks:
    run_dir_check:
      _target_: nerf_lab.user_errors.RunDirCheck
  output_subdir: .hydra
  overrides:
    hydra:
    - hydra.sweep.dir=multiruns/frontier/fern_40min
    - hydra.mode=MULTIRUN
    task:
    - experiment=frontier
    - data=llff
    - data.root=../shared/data/fern
    - grid.frontier_budgets=00:00:40:00
    - system.turntable_frames=0
    - data.val_views=1
    - frontier_setting=mlp
  job:
    name: train
    chdir: false
    override_dirname: data.root=../shared/data/fern,data.val_views=1,data=llff,experiment=frontier,frontier_setting=mlp,grid.frontier_budgets=00:00:40:00,system.turntable_frames=0
    id: ???
    num: ???
    config_name: train
    env_set: {}
    env_copy: []
    config:
      override_dirname:
        kv_sep: '='
        item_sep: ','
        exclude_keys: []
  runtime:
    version: 1.3.8
    version_base: '1.3'
    cwd: .
    config_sources:
    - path: hydra.conf
      schema: pkg
      provider: hydra
    - path: conf
      schema: file
      provider: main
    - path: ''
      schema: structured
      provider: schema
    output_dir: ???
    choices:
      debug: null
      hparams_search: null
      experiment: frontier
      frontier_setting: mlp
      scale: cpu
      hydra: default
      paths: default
      logger: csv
      distill: none
      callbacks: default
      trainer: default
      scheduler: exponential
      loss: mse
      system: default
      model: fast
      optimizer: adam
      preprocess: none
      data: llff
      hydra/env: default
      hydra/callbacks: null
      hydra/job_logging: default
      hydra/hydra_logging: default
      hydra/hydra_help: default
      hydra/help: default
      hydra/sweeper: basic
      hydra/launcher: basic
      hydra/output: default
  verbose: false
task_name: train
seed: 0
seeds: 1
threads: auto
ckpt_path: null
allocator:
  _target_: nerf_lab.allocator.keep_freed_memory
  mmap_threshold_mb: 32
  trim_threshold_mb: 1024
data:
  _target_: nerf_lab.data.datamodule.NeRFDataModule
  root: ../shared/data/fern
  scene: null
  reader:
    _target_: nerf_lab.data.llff.read_llff
    _partial_: true
    factor: null
    llffhold: 8
    bd_factor: 0.75
  cache_dir: ${paths.cache_dir}/scenes
  resolution: null
  background: auto
  near: auto
  far: auto
  ndc: auto
  scene_type: auto
  contraction: auto
  batch_size: 1024
  batch_mode: rays
  patch_size: 32
  n_patches: 1
  precrop_steps: auto
  precrop_frac: 0.5
  precrop_seconds: auto
  val_views: 1
  test_views: null
preprocess: {}
optimizer:
  _target_: nerf_lab.optim.adam
  _partial_: true
  lr: ${model.lr}
  betas:
  - 0.9
  - 0.999
  eps: 1.0e-08
  weight_decay: 0.0
model:
  field:
    _target_: nerf_lab.fields.NeRFField
    depth: 3
    width: 128
    skips: []
    pos_freqs: 8
    dir_freqs: 4
    use_viewdirs: auto
    density_activation: softplus
    density_bias: -1.0
    fuse_linear_relu: true
  coarse_field:
    _target_: nerf_lab.fields.NeRFField
    depth: 2
    width: 64
    skips: []
    pos_freqs: 8
    dir_freqs: 4
    use_viewdirs: ${model.field.use_viewdirs}
    density_activation: softplus
    density_bias: -1.0
    fuse_linear_relu: ${model.field.fuse_linear_relu}
  fine_field: ${model.field}
  n_coarse: 32
  n_fine: 32
  lr: 0.005
  last_interval: far
  micro_batch: 256
  occupancy: false
  aabb: auto
system:
  _target_: nerf_lab.system.NeRFSystem
  coarse_field: ${model.coarse_field}
  fine_field: ${model.fine_field}
  loss: ${loss}
  startup_loss:
    _target_: nerf_lab.losses.MSELoss
  optimizer: ${optimizer}
  scheduler: ${scheduler}
  n_coarse: ${model.n_coarse}
  n_fine: ${model.n_fine}
  near: ${data.near}
  far: ${data.far}
  ndc: ${oc.select:data.ndc,null}
  contract: ${oc.select:data.contraction,false}
  last_interval: ${model.last_interval}
  background: ${data.background}
  loss_weights:
    coarse: 1.0
    fine: 1.0
  micro_batch: ${model.micro_batch}
  compile_fields: false
  render_chunk: auto
  output_dir: ${paths.output_dir}
  turntable_frames: 0
  lpips_nets:
  - alex
  - vgg
  lpips_weights:
    alex: null
    vgg: null
  scheduler_interval: step
  max_skipped_in_row: 25
  occupancy: ${model.occupancy}
  occupancy_grid:
    _target_: nerf_lab.occupancy.OccupancyGrid
    _partial_: true
    aabb: ${model.aabb}
    resolution: 64
    update_every: 16
    warmup_steps: 256
    decay: 0.8
    threshold: 0.01
loss:
  _target_: nerf_lab.losses.MSELoss
scheduler:
  _target_: nerf_lab.schedules.exponential_decay
  _partial_: true
  final_ratio: 0.1
  total_steps: ${trainer.max_steps}
  warmup_steps: 0
  warmup_start_ratio: 0.01
  time_budget: ${trainer.max_time}
trainer:
  _target_: lightning.pytorch.Trainer
  default_root_dir: ${paths.output_dir}
  max_steps: 1000000
  max_time: ${grid.budget}
  accelerator: auto
  devices: 1
  precision: auto
  check_val_every_n_epoch: null
  val_check_interval: 1000
  num_sanity_val_steps: 0
  log_every_n_steps: 25
  enable_model_summary: false
  deterministic: false
callbacks:
  model_checkpoint:
    _target_: lightning.pytorch.callbacks.ModelCheckpoint
    dirpath: ${paths.output_dir}/checkpoints
    filename: step{step:06d}
    auto_insert_metric_name: false
    save_last: true
    save_top_k: 1
    every_n_train_steps: 500
  cost_meter:
    _target_: nerf_lab.callbacks.CostMeter
  interrupt_checkpoint:
    _target_: nerf_lab.callbacks.InterruptCheckpoint
  progress_bar:
    _target_: lightning.pytorch.callbacks.TQDMProgressBar
    refresh_rate: 10
  lr_monitor:
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: step
  collapse_guard:
    _target_: nerf_lab.callbacks.CollapseGuard
    check_every: 50
    probe_rays: 512
    min_step: 200
    patience: 4
    background_share: 0.9
    colour_tol: 0.1
    min_improvement_db: 0.5
    restart: true
    max_restarts: 2
    remedies:
    - mse_startup
    - longer_startup
    - lower_lr
    - next_seed
distill: {}
logger:
  csv:
    _target_: lightning.pytorch.loggers.CSVLogger
    save_dir: ${paths.output_dir}
    name: logs
    version: ''
paths:
  output_dir: ${hydra:runtime.output_dir}
  cache_dir: ${oc.env:NERF_LAB_CACHE,.cache}
grid:
  'N': 500
  N10: 5000
  teacher_n_coarse: 32
  teacher_n_fine: 32
  teacher_batch: 256
  teacher_micro_batch: 128
  arch_n_coarse: 32
  arch_n_fine: 32
  arch_batch: 256
  arch_micro_batch: 128
  arch_lr: 0.0005
  steps: 2000
  epoch_fraction: 0.0625
  epoch_gamma: 0.957603
  budget: 00:00:05:00
  budgets: 00:00:01:00,00:00:02:00,00:00:05:00,00:00:10:00
  frontier_budgets: 00:00:40:00
