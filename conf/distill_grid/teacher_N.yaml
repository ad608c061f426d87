# @package _global_
# The teacher: the paper's 8x256 field, trained for N steps (grid.N).
defaults:
  - override /model: default
model:
  n_coarse: ${grid.teacher_n_coarse}
  n_fine: ${grid.teacher_n_fine}
  micro_batch: ${grid.teacher_micro_batch}
data:
  batch_size: ${grid.teacher_batch}
trainer:
  max_steps: ${grid.N}
