# @package _global_
# The 2x128 student distilled from the hash-grid teacher (the sweep's teacher_hashgrid_10N run dir), N steps.
defaults:
  - override /model: small
  - override /distill: teacher
distill:
  teacher: ${hydra:runtime.output_dir}/../teacher_hashgrid_10N_s${seed}
trainer:
  max_steps: ${grid.N}
