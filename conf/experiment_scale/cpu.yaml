# @package grid
# The distillation grid at this 2-core CPU's scale (docs/distillation.md: Distillation): N student steps; the
# teacher is the paper's 8x256 field with fewer samples per ray and smaller batches than the paper's.
N: 500
N10: 5000
teacher_n_coarse: 32
teacher_n_fine: 32
teacher_batch: 256
teacher_micro_batch: 128
# architecture: what both fields train with (one factor per comparison: only the field differs)
arch_n_coarse: 32
arch_n_fine: 32
arch_batch: 256
arch_micro_batch: 128
arch_lr: 5.0e-4
steps: 2000                # loss_zoo: steps per run
epoch_fraction: 0.0625     # settings_abc: the seed's epochs x this (A's 16 epochs are one pass over the training rays)
epoch_gamma: 0.957603       # settings_abc: the lr factor per such epoch, 0.5 ** epoch_fraction: it halves once per pass, as the seed's did
budget: "00:00:05:00"      # budget: each setting's wall-clock training time (DD:HH:MM:SS)
budgets: "00:00:01:00,00:00:02:00,00:00:05:00,00:00:10:00"   # budget: the wall-clock budgets each setting trains for
frontier_budgets: "00:00:02:00,00:00:05:00"   # frontier: the wall-clock budgets each setting trains for
