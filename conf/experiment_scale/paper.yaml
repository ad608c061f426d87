# @package grid
# The seed report's step counts (10k and 100k) and the paper's sampling and batch: a GPU's work.
N: 10000
N10: 100000
teacher_n_coarse: 64
teacher_n_fine: 128
teacher_batch: 4096
teacher_micro_batch: 1024
# architecture: what both fields train with (one factor per comparison: only the field differs)
arch_n_coarse: 64
arch_n_fine: 128
arch_batch: 4096
arch_micro_batch: 1024
arch_lr: 5.0e-4
steps: 200000              # loss_zoo: the paper's run length
epoch_fraction: 1.0        # settings_abc: the seed's epochs as they were
epoch_gamma: 0.5           # settings_abc: the seed's step schedule, x0.5 per epoch
budget: "00:01:00:00"      # budget: an hour per setting
budgets: "00:00:05:00,00:00:20:00,00:01:00:00"   # budget: the wall-clock budgets each setting trains for
frontier_budgets: "00:00:05:00,00:00:20:00,00:01:00:00"   # frontier: the wall-clock budgets each setting trains for
