# Run dirs: runs/<timestamp>/, sweeps: multiruns/<timestamp>/<job number>/. The microseconds keep two
# runs started in the same second from sharing a dir.
run:
  dir: runs/${now:%Y-%m-%d_%H-%M-%S_%f}
sweep:
  dir: multiruns/${now:%Y-%m-%d_%H-%M-%S_%f}
  subdir: ${hydra.job.num}
job:
  chdir: false
# an unwritable hydra.run.dir / hydra.sweep.dir is one line (exit 2) before Hydra tries to create it
callbacks:
  run_dir_check:
    _target_: nerf_lab.tools.user_errors.RunDirCheck
