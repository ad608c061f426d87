# @package _global_
# distilled_10N without the novel-view rays (teacher_novel_rgb = 0): what the views no camera saw add.
defaults:
  - override /model: small
  - override /distill: teacher
distill:
  teacher: ${hydra:runtime.output_dir}/../teacher_10N_s${seed}
  objective:
    teacher_novel_rgb: 0.0
trainer:
  max_steps: ${grid.N}
