"""Training orchestration: the LightningModule (:mod:`~nerf_lab.training.system`), its callbacks, a run from
config to metrics.json (:mod:`~nerf_lab.training.run`, :mod:`~nerf_lab.training.record`), distillation, the
optimiser and schedules, config checks, reading saved runs, and Lightning's private names in one adapter."""
