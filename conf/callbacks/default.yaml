model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: "step{step:06d}"
  auto_insert_metric_name: false
  save_last: true
  save_top_k: 1
  every_n_train_steps: 500
cost_meter:
  _target_: nerf_lab.training.callbacks.CostMeter
# the heap's free pages back to the OS every every_n_steps steps (null: never in training) and before the test pass:
# what allocator.keep_freed_memory keeps grows with an occupancy grid's ever-changing sizes (docs/performance.md)
freed_memory:
  _target_: nerf_lab.training.callbacks.ReturnFreedMemory
  every_n_steps: 100
# Ctrl-C or SIGTERM: save checkpoints/last.ckpt and a metrics.json with status interrupted and the resume command
interrupt_checkpoint:
  _target_: nerf_lab.training.callbacks.InterruptCheckpoint
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
# Watches fixed foreground training rays for the empty-scene collapse (docs/startup.md: Start-up); on a collapse it
# warns, records it in metrics.json and, with restart, starts again from a fresh init with the next remedy.
collapse_guard:
  _target_: nerf_lab.training.callbacks.CollapseGuard
  check_every: 50          # steps between checks (each renders probe_rays rays, no gradient)
  probe_rays: 512
  min_step: 200            # no verdict before this step
  patience: 4              # collapsed checks in a row that make a collapse
  background_share: 0.9    # a check is collapsed when more than this share of fg rays render as background
  colour_tol: 0.1          # "as background": every channel within this of the background colour
  min_improvement_db: 0.5  # ... and fg PSNR rose less than this over those checks
  restart: true
  max_restarts: 2
  # what each restart changes, in order, on top of the ones before (nerf_lab/training/remedies.py); a remedy already in
  # place is passed over: mse_startup (the start-up's loss MSE), longer_startup (twice the start-up),
  # lower_lr (half the lr), next_seed
  remedies: [mse_startup, longer_startup, lower_lr, next_seed]
# A live view of the run in the browser on the current weights (nerf_lab/training/viewer.py; pip install -e
# '.[viewer]'): callbacks.viewer=true, or these options with callbacks.viewer.enabled=true. Frames render between
# steps only while they have taken under max_share of the training time.
viewer:
  _target_: nerf_lab.training.viewer.LiveViewer
  enabled: false
  host: 127.0.0.1
  port: 8080
  preview_size: 64      # longest side in pixels while the camera moves
  refined_size: 200     # ... once it has stood still settle_seconds
  settle_seconds: 0.5
  max_share: 0.03
