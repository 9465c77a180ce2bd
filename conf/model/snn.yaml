# The paper's spiking actor-critic (section 3.2): ModelConfig's defaults (uav_snn_rl/models/config.py:
# name snn, T = 20, beta = 0.9, 256-64 hidden LIF neurons, ...); model=ann is the ANN twin.
