"""A new model kind in one file: the exact GP whose noise variance is the task's own."""

from gp_rhc.models.base import register_model
from gp_rhc.models.exact import ExactGPModel


def task_noise_gp(task, config, seed):
    return ExactGPModel(
        task.input_dim,
        task.state_dim,
        kernel=config.kernel,
        lengthscale=config.lengthscale,
        outputscale=config.outputscale,
        noise=max(task.noise_std**2, 1e-8),
        mean=task.mean_function,
    )


register_model("exact_task_noise", task_noise_gp)
