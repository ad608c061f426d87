# @package _global_
# The 2x128 student alone, 10N steps.
defaults:
  - override /model: small
trainer:
  max_steps: ${grid.N10}
