import os
import sys

# The shared modules live at the repository root.
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

# One torch thread in the test processes: pytest-xdist already runs a worker per core, and torch's
# default of one thread per core makes the in-process tests' tiny networks wait on each other.
try:
    import torch

    torch.set_num_threads(1)
except ImportError:
    pass
