# @package hydra.sweeper.params
# seeds=9: every setting of the sweep with seeds 0,1,2,3,4,5,6,7,8 (the report gives mean ± std over them).
seed: 0,1,2,3,4,5,6,7,8
