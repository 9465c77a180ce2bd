# How a run executes, never what it computes (RuntimeConfig in uav_snn_rl/training/config.py): threads, native
# kernels, the event-driven inference path, torch.compile, the paper collector's lean loop. A resumed run may
# change them; every combination gives the same numbers (tests check the bit-equality of each path).
