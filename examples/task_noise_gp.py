"""A new model kind in one file: the exact GP whose noise variance is the task's own."""

import dataclasses

from gp_rhc.models.base import exact_gp, register_model


def task_noise_gp(task, config, seed):
    return exact_gp(task, dataclasses.replace(config, noise=max(task.noise_std**2, 1e-8)), seed)


register_model("exact_task_noise", task_noise_gp)
