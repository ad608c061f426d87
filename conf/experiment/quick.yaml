# @package _global_
# A one-minute look at a scene: the small model, 300 steps.
defaults:
  - override /model: small

trainer:
  max_steps: 300
  val_check_interval: 100
system:
  turntable_frames: 12
