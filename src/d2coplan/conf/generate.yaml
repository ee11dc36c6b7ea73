# python -m d2coplan.data: generate (or reuse) a labelled dataset of scenes + Expert actions.
defaults:
  - world: paper  # the scene geometry (conf/world/paper.yaml)
  - override hydra/job_logging: when_used  # <job>.log appears only when something is logged
  - _self_

n_scenes: 40000  # scenes to generate (the paper's dataset size)
n_robots: 20  # robots per scene (the paper trains on 20)
seed: 0  # dataset seed: same seed and config, same bytes
chunk: 1000  # scenes sampled and labelled at a time (part of the cache key)
cache_dir: ${oc.env:D2COPLAN_CACHE,${hydra:runtime.cwd}/.cache/d2coplan}  # where datasets are cached

hydra:
  run:
    dir: outputs/data/${now:%Y-%m-%d_%H-%M-%S}
