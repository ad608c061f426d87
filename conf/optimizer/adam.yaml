# Adam (nerf_lab/training/optim.py): the NeRF paper's betas and epsilon, no weight decay; the step size is the model
# preset's (model.lr). A model preset that trains with other settings chooses another optimizer config in its
# defaults list (model=hashgrid: optimizer=instant_ngp).
_target_: nerf_lab.training.optim.adam
_partial_: true
lr: ${model.lr}
betas: [0.9, 0.999]
eps: 1.0e-8
weight_decay: 0.0
