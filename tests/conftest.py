import os
import sys

# The shared modules live at the repository root.
# default of one thread per core makes the in-process tests' tiny networks wait on each other.
try:
    import torch

    torch.set_num_threads(1)
except ImportError:
    pass
