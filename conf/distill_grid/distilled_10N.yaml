# @package _global_
# The 2x128 student distilled from the 10N-step teacher (the sweep's teacher_10N run dir), N steps.
defaults:
  - override /model: small
  - override /distill: teacher
distill:
  teacher: ${hydra:runtime.output_dir}/../teacher_10N_s${seed}
trainer:
  max_steps: ${grid.N}
