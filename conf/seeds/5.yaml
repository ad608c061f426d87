# @package hydra.sweeper.params
# seeds=5: every setting of the sweep with seeds 0,1,2,3,4 (the report gives mean ± std over them).
seed: 0,1,2,3,4
