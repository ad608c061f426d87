# @package hydra.sweeper.params
# seeds=3: every setting of the sweep with seeds 0,1,2 (the report gives mean ± std over them).
seed: 0,1,2
