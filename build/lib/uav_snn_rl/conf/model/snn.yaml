# The paper's spiking actor-critic (section 3.2); its numbers (T = 20, beta = 0.9, ...) are the schema's
# defaults: ModelConfig in uav_snn_rl/models/config.py
name: snn
