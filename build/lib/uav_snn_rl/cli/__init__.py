"""Command-line entry points, the top layer: the only modules that print tables or exit.

``uav-snn-train`` (:mod:`.train`), ``uav-snn-eval`` (:mod:`.evaluate`), ``uav-snn-report``, ``uav-snn-aggregate``
and ``uav-snn-export-nir``; below them training, evaluation, reporting, export; below those envs and models.
"""
