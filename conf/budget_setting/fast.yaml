# @package _global_
# model=fast for the budget's wall-clock time.
defaults:
  - override /model: fast
