# @package hydra.sweeper.params
# seeds=2: every setting of the sweep with seeds 0,1 (the report gives mean ± std over them).
seed: 0,1
