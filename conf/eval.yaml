# uav-snn-eval: fields documented in uav_snn_rl/cli/evaluate.py (EvalConfig)
defaults:
  - eval_schema
  - task: null  # task=NAME picks a level of conf/task/ (default: the checkpoint's own; paper for a baseline)
  - _self_

hydra:
  help:  # --help: the groups this command reads, every setting with its one-line documentation
    template: ${uav_help:eval}
  run:
    dir: outputs/eval/${now:%Y-%m-%d_%H-%M-%S}_${policy}
  job:
    chdir: false
