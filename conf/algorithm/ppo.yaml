# The paper's PPO numbers (section 3.4.3) are the schema's defaults: AlgorithmConfig in
# uav_snn_rl/training/config.py, one line of documentation per field. Override any of them here or on the
# command line (algorithm.epochs=4).
# With model.memory other than none the update runs over chunks of algorithm.chunk_length decisions (truncated
# back-propagation through time; docs/memory.md, "Training with memory"); a memoryless actor ignores it.
