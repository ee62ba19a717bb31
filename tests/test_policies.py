"""Bounded policy classes: box, Lipschitz bounds, parameter vectors, batched evaluation."""

import pytest
import torch

from gp_rhc.envs import make
from gp_rhc.policies import (
    AffinePolicy,
    MLPPolicy,
    Population,
    RBFPolicy,
    adversary_policy,
    agent_policy,
    eta_policy,
    make_policy,
)

LOW, HIGH = torch.tensor([-2.0, 0.0]), torch.tensor([2.0, 1.0])


def classes():
    g = torch.Generator().manual_seed(0)
    centers = torch.rand(6, 3, generator=g, dtype=torch.float64) * 2 - 1
    return [
        AffinePolicy(3, LOW, HIGH),
        AffinePolicy(3, LOW, HIGH, features=[1]),
        RBFPolicy(3, LOW, HIGH, centers=centers, lengthscale=0.4),
        MLPPolicy(3, LOW, HIGH, hidden=(8, 8)),
    ]


@pytest.mark.parametrize("index", range(4))
def test_outputs_stay_in_the_box_and_lipschitz_bound_holds(index):
    pol = classes()[index].randomize(torch.Generator().manual_seed(index), scale=2.0)
    g = torch.Generator().manual_seed(10 + index)
    x1 = torch.randn(3000, 3, generator=g, dtype=torch.float64) * 3
    x2 = x1 + 0.01 * torch.randn(3000, 3, generator=g, dtype=torch.float64)
    with torch.no_grad():
        y1, y2 = pol(x1), pol(x2)
    assert (y1 >= LOW).all() and (y1 <= HIGH).all()
    slope = ((y1 - y2).norm(dim=-1) / (x1 - x2).norm(dim=-1)).max()
    L = pol.lipschitz()
    assert slope <= L * (1 + 1e-9), f"slope {slope} exceeds the stated bound {L}"
    assert slope > 1e-3 * L or index == 1


def test_vector_roundtrip_and_batched_evaluation():
    pol = AffinePolicy(3, LOW, HIGH, features=[0, 2]).randomize(torch.Generator().manual_seed(1))
    v = pol.vector()
    assert v.numel() == 2 * 2 + 2
    x = torch.randn(4, 5, 3, dtype=torch.float64)
    thetas = torch.stack([v, 2 * v, -v, torch.zeros_like(v)])
    batched = pol.evaluate(thetas, x)
    for k in range(4):
        pol.set_vector(thetas[k])
        assert torch.allclose(batched[k], pol(x[k]))


@pytest.mark.parametrize("index", [1, 2])
def test_population_runs_member_k_on_rollout_k_of_every_group(index):
    """Rollout j of s [m*K, ..., d] is member j % K's: checked against each member run
    alone (the affine class is vectorised over all m groups, the RBF class is not)."""
    g = torch.Generator().manual_seed(3)
    pols = [classes()[index].randomize(g, scale=1.5) for _ in range(3)]
    pop = Population.of(pols)
    s = torch.randn(4 * 3, 2, 3, generator=g, dtype=torch.float64)  # m = 4 groups of K = 3
    with torch.no_grad():
        out = pop(s)
        for j in range(len(s)):
            assert torch.allclose(out[j], pols[j % 3](s[j]), atol=1e-14)


def test_task_factories_have_the_task_dimensions():
    task = make("pendulum")
    assert agent_policy(task)(torch.zeros(2)).shape == (1,)
    assert adversary_policy(task)(torch.zeros(7, 2)).shape == (7, 2)
    eta = eta_policy(task, kind="mlp", hidden=(4,))
    out = eta(torch.zeros(3, 5))
    assert out.shape == (3, 2) and out.abs().max() <= 1


def test_bad_policy_construction_and_inputs():
    with pytest.raises(ValueError, match="low < high"):
        AffinePolicy(2, [1.0], [1.0])
    with pytest.raises(ValueError, match=r"`features` must index inputs 0..1"):
        AffinePolicy(2, [-1.0], [1.0], features=[2])
    with pytest.raises(ValueError, match="unknown policy class 'cnn'"):
        make_policy("cnn", 2, [-1.0], [1.0])
    with pytest.raises(ValueError, match=r"AffinePolicy expects inputs \[\.\.\., 2\]"):
        AffinePolicy(2, [-1.0], [1.0])(torch.zeros(3))
    with pytest.raises(ValueError, match="parameter vector must have 3 entries"):
        AffinePolicy(2, [-1.0], [1.0]).set_vector(torch.zeros(2))
