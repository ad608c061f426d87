# @package _global_
# The 2x128 student alone, N steps.
defaults:
  - override /model: small
trainer:
  max_steps: ${grid.N}
