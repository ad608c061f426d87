# Where runs and caches go. The run dir is Hydra's output dir (see conf/hydra/default.yaml).
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${oc.env:NERF_LAB_CACHE,.cache}
