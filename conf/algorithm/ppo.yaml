# The paper's PPO numbers (section 3.4.3)
gamma: 0.99
actor_lr: 3.0e-4
critic_lr: 1.0e-3
clip_epsilon: 0.2
epochs: 10
entropy_coeff: 0.0005
critic_coeff: 0.5
max_grad_norm: 1.0
advantage: mc
