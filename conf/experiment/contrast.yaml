# @package _global_
# The seed report's Table 4 at this machine's scale: the default scene and CPU preset trained on the original
# images and on contrast-adjusted ones (gain 0.3, 0.6, 1.2, 2 at bias 1.5 on the 8-bit scale); each run's
# metrics.json has both evaluation spaces (quality.test.psnr_original, psnr_enhanced, ...) and the clipped
# fractions.   python train.py -m experiment=contrast   -> <sweep dir>/<case>_s<seed>/
defaults:
  - /contrast_case: original
  - override /preprocess: contrast
trainer:
  max_steps: 2000
hydra:
  sweep:
    dir: multiruns/contrast/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra.runtime.choices.contrast_case}_s${seed}
  sweeper:
    params:
      seed: ${nerf_lab.seed_list:${seeds}}
      contrast_case: original,gain0.3,gain0.6,gain1.2,gain2
