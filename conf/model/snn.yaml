# The paper's spiking actor-critic (section 3.2)
name: snn
num_steps: 20
beta: 0.9
