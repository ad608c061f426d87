# Distillation from a saved teacher run (nerf_lab.training.distill, docs/distillation.md: Distillation):
#   python train.py model=small distill=teacher distill.teacher=runs/<teacher run dir>
# The teacher renders its targets once (every training ray and novel_views extra views); they are cached
# under paths.cache_dir/teacher_targets, so a second student of the same teacher renders nothing.
_target_: nerf_lab.training.distill.Distillation
teacher: null              # a teacher run dir (its checkpoints/last.ckpt) or a .ckpt inside one
objective:
  _target_: nerf_lab.training.distill.DistillObjective
  gt_weight: 1.0           # the zoo loss against the ground truth (0: pure distillation)
  teacher_rgb: 1.0         # the zoo loss of the student's colour against the teacher's, on training rays
  teacher_novel_rgb: 1.0   # the same on novel-view rays, where only the teacher supervises (0: no novel views)
  teacher_depth: 0.0       # squared depth difference, in units of (far - near)
  teacher_opacity: 0.0     # squared opacity difference
novel_views: 20            # extra views no training camera saw, at the run's working resolution
novel_fraction: 0.25       # share of each batch drawn from the novel views' rays (patches, with batch_mode=patches)
novel_jitter_share: 0.5    # of the novel views: jittered training poses; the rest random in the cameras' band
novel_jitter_deg: 5.0      # a jittered pose moves 0.25-1 x this in azimuth and elevation
novel_seed: 0              # the novel poses' draw (part of the cache key)
allow_other_scene: false   # a teacher trained on other data is an error; true: a warning
cache_dir: ${paths.cache_dir}/teacher_targets
render_chunk: 4096         # rays per teacher render chunk
# A lean teacher pass: rays whose coarse opacity is at most skip_empty_below skip the fine pass and show the
# background through their coarse opacity. It is tried first on lean_probe_rays random training rays against
# the exact pass and dropped (with a warning) when their colours differ by more than lean_tolerance on
# average: a teacher whose coarse field sees nothing (dead ReLU density) would otherwise teach an empty scene
# (docs/distillation.md: Distillation). 0: every ray exactly as the teacher's own test pass renders it.
skip_empty_below: 1.0e-3
lean_tolerance: 0.005
lean_probe_rays: 4096
