# @package hydra.sweeper.params
# seeds=1: every setting of the sweep with seeds 0 (the report gives mean ± std over them).
seed: 0
