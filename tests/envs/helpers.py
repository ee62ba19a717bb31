import torch

from gp_rhc.envs import Task


def uniform(low: torch.Tensor, high: torch.Tensor, n: int, gen: torch.Generator) -> torch.Tensor:
    return low + torch.rand(n, low.numel(), generator=gen, dtype=torch.float64) * (high - low)


def random_inputs(task: Task, n: int, seed: int = 0):
    """n uniform draws of (s, a, abar) from the task's operating box."""
    gen = torch.Generator().manual_seed(seed)
    z = uniform(task.input_low, task.input_high, n, gen)
    return task.split(z)


def constant(value, dim: int):
    v = torch.as_tensor(value, dtype=torch.float64).expand(dim)

    def policy(s):
        return v.expand(*s.shape[:-1], dim)

    return policy
