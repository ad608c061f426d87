# @package hydra.sweeper.params
# seeds=4: every setting of the sweep with seeds 0,1,2,3 (the report gives mean ± std over them).
seed: 0,1,2,3
