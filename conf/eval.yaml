# uav-snn-eval: fields documented in uav_snn_rl/cli/evaluate.py (EvalConfig)
defaults:
  - eval_schema
  - _self_

hydra:
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}_${policy}
  job:
    chdir: false
