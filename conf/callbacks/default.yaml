model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step{step:06d}"
  auto_insert_metric_name: false
  save_last: true
  save_top_k: 1
  every_n_train_steps: 500
cost_meter:
  _target_: nerf_lab.callbacks.CostMeter
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
