"""The config layer: the typed run config (:mod:`.types`), the ConfigStore schemas (:mod:`.store`)
and the loader that turns a composed Hydra config into typed objects (:mod:`.loader`).

The public entry points are :mod:`d2coplan.configs` and :mod:`d2coplan.hydra_config`, which also
load the experiments' schemas; this package imports nothing itself, so that lower layers can
import :mod:`.types` alone.
"""
