# @package _global_
# model=small for the budget's wall-clock time.
defaults:
  - override /model: small
