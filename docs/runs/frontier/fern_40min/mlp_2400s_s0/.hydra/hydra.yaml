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
    - seed=0
    - frontier_setting=mlp
    - grid.budget=00\:00\:40\:00
    - experiment=frontier
    - data=llff
    - data.root=../shared/data/fern
    - grid.frontier_budgets=00\:00\:40\:00
    - system.turntable_frames=0
    - data.val_views=1
  job:
    name: train
    chdir: false
    override_dirname: data.root=../shared/data/fern,data.val_views=1,data=llff,experiment=frontier,frontier_setting=mlp,grid.budget=00\:00\:40\:00,grid.frontier_budgets=00\:00\:40\:00,seed=0,system.turntable_frames=0
    id: '0'
    num: 0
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
    output_dir: multiruns/frontier/fern_40min/mlp_2400s_s0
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
