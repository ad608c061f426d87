# TensorBoard (pip install -e '.[tensorboard]'): the scalars, the validation images, and the hyper-parameters with
# the final test metrics (the HParams tab), in <run dir>/logs/tensorboard/ (nerf_lab/training/loggers.py).
#   tensorboard --logdir runs/   (or a sweep's dir: multiruns/<stamp>)
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}/logs   # beside the CSV's metrics.csv: a collapse restart moves both to attempts/<k>/
  name: tensorboard
  version: ""                          # no version_<n>/: one fixed dir per run
  default_hp_metric: false             # the hparams are written once, with the final metrics, after the test pass
