# The in-process tests' networks are tiny: torch's default of one thread per core only makes
# them wait on each other. (The repository's modules import through the editable install,
# `-e .` in requirements.txt; the scripts' folders through pyproject.toml's pytest pythonpath.)
try:
    import torch

    torch.set_num_threads(1)
except ImportError:
    pass
