import torch
from hypothesis import settings

# Property tests are derandomized: the same examples every run, so CI cannot flake.
settings.register_profile("gp_rhc", derandomize=True, max_examples=60, deadline=None)
settings.load_profile("gp_rhc")
torch.set_default_dtype(torch.float64)
