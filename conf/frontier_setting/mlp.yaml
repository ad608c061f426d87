# @package _global_
# The default CPU preset (model=fast): the vanilla coarse/fine MLP, every sample evaluated.
defaults:
  - override /model: fast
