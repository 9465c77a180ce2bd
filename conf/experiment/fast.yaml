# @package _global_
# Fast training: many envs in one batched env, TorchRL Collector, minibatch PPO, periodic deterministic eval.
# Every number here has a reason; the paper protocol (experiment=paper) is untouched.
defaults:
  - override /collector: vector
  - override /curriculum: none
experiment_name: fast
seed: 0
model:
  head_reset: none         # output heads as leaky integrators: the paper's firing heads hold the read-out near the
                           # threshold, so the mean thrust started at 0.46 of 0.7 and the SNN flew 41-42 steps (docs/results.md)
  squash_mean: false       # the paper's 0.7*tanh mean caps the deterministic thrust at 0.42 (40.4-step bound);
                           # unsquashed the SNN flies 38.0-39.0 steps (docs/results.md, "Fast preset")
algorithm:                 # advantage stays mc (Monte Carlo returns, bootstrapped at the batch cut): it reached 99%
                           # in fewer frames than GAE(0.95) on 3 of 3 ANN seeds (98-131k vs 131-197k, docs/results.md)
  epochs: 4                # fewer passes over larger batches
  minibatch_size: 4096     # big minibatches amortise the per-op cost of the SNN's time loop
  actor_lr: 2.0e-3         # larger steps: the batch gradient is far less noisy than one episode's; the SNN
  critic_lr: 2.0e-3        # reached 99% in 164-197k frames with 2e-3 against 197-246k with 1e-3 (docs/results.md)
  entropy_coeff: 0.0       # exploration comes from the learned std
train:
  episodes: 1000000        # the frame budget below ends the run
  max_frames: 600000
  eval_every: 1            # updates between deterministic evaluations (eval/success_rate; ~0.4 s each for the SNN)
  checkpoint_every: 2000
