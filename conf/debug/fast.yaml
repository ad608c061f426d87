# @package _global_
# A few steps end to end, for smoke tests: python train.py debug=fast
trainer:
  max_steps: 5
  val_check_interval: 5
  log_every_n_steps: 1
system:
  turntable_frames: 2
data:
  val_views: 1
  test_views: 2
