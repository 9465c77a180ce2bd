# W&B in offline mode: files under the run dir, never the network
name: wandb
mode: offline
