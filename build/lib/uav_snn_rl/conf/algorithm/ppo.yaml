# The paper's PPO numbers (section 3.4.3) are the schema's defaults: AlgorithmConfig in
# uav_snn_rl/training/config.py, one line of documentation per field. Override any of them here or on the
# command line (algorithm.epochs=4).
