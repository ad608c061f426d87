# Instant-NGP's Adam (Müller et al. 2022): beta2 0.99, epsilon 1e-15 and an L2 of 1e-6 on the MLP weights (the
# hash table takes none: nerf_lab/training/optim.py); model=hashgrid trains with it.
_target_: nerf_lab.training.optim.adam
_partial_: true
lr: ${model.lr}
betas: [0.9, 0.99]
eps: 1.0e-15
weight_decay: 1.0e-6
