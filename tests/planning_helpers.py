import torch

from gp_rhc.hallucination import CommonNoise, HallucinatedModel
from gp_rhc.models import ExactGPModel


def trained_model(
    task, n: int, seed: int = 0, lengthscale: float = 2.0, outputscale: float = 0.01
) -> ExactGPModel:
    """An exact GP on n uniform transitions of the task's operating box (fixed hyperparameters)."""
    g = torch.Generator().manual_seed(seed)
    low, high = task.input_low, task.input_high
    Z = low + torch.rand(n, low.numel(), generator=g, dtype=torch.float64) * (high - low)
    s, a, abar = task.split(Z)
    Y = task.dynamics(s, a, abar) - s
    Y = Y + task.noise_std * torch.randn(Y.shape, generator=g, dtype=torch.float64)
    model = ExactGPModel(
        low.numel(),
        task.state_dim,
        lengthscale=lengthscale,
        outputscale=outputscale,
        noise=max(task.noise_std**2, 1e-6),
    )
    model.set_data(Z, Y)
    return model


def hallucinated(task, n_data=200, beta=1.0, n=8, seed=0):
    noise = CommonNoise.draw(task, n, torch.Generator().manual_seed(seed))
    return HallucinatedModel(task, trained_model(task, n_data, seed), beta, noise)
