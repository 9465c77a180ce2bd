# W&B in offline mode: files under the run dir, never the network. To upload a finished run later:
#   wandb sync RUN_DIR/wandb/offline-run-*      (after `wandb login` or with WANDB_API_KEY set)
# logger.mode=online logs live and needs the key (refused in one line without it)
name: wandb
mode: offline
