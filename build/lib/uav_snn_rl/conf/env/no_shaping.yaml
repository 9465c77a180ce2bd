# env/default.yaml without the reward shaping: the progress, alignment, stability and corridor terms are 0.
# The env's own terms (step penalty, window/success rewards, penalties, centering and lateral terms) are kept.
# Used by the shaping ablation (+sweep=ablate_shaping); on its own: uav-snn-train env=no_shaping
defaults:
  - default
  - _self_

progress_coeff: 0.0
align_max: 0.0
align_coeff: 0.0
stability_coeff: 0.0
corridor_bonus: 0.0
