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
        RBFPolicy(3, LOW, HIGH, centers=centers, lengthscale=[0.3, 0.6, 1.0], periodic=[1]),
    ]


@pytest.mark.parametrize("index", range(5))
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


@pytest.mark.parametrize("index", [None, 4])
def test_vector_roundtrip_and_batched_evaluation(index):
    """evaluate(thetas, x)[k] is the policy with parameters thetas[k] (affine and RBF)."""
    g = torch.Generator().manual_seed(1)
    pol = AffinePolicy(3, LOW, HIGH, features=[0, 2]) if index is None else classes()[index]
    pol.randomize(g)
    v = pol.vector()
    assert v.numel() == (2 * 2 + 2 if index is None else 2 * 6 + 2)
    x = torch.randn(4, 5, 3, dtype=torch.float64)
    thetas = torch.stack([v, 2 * v, -v, torch.zeros_like(v)])
    batched = pol.evaluate(thetas, x)
    for k in range(4):
        pol.set_vector(thetas[k])
        assert torch.allclose(batched[k], pol(x[k]))


@pytest.mark.parametrize("index", [1, 2, 4])
def test_population_runs_member_k_on_rollout_k_of_every_group(index):
    """Rollout j of s [m*K, ..., d] is member j % K's: checked against each member run
    alone (the affine and RBF classes are vectorised over all m groups, the MLP is not)."""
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


def test_periodic_rbf_policy_is_periodic_in_its_angles_only():
    """A turn of the periodic input leaves the action unchanged; a turn of another input,
    or of the same input in the Euclidean class, changes it."""
    g = torch.Generator().manual_seed(4)
    centers = torch.rand(6, 3, generator=g, dtype=torch.float64) * 2 - 1
    periodic = RBFPolicy(3, LOW, HIGH, centers=centers, lengthscale=0.5, periodic=[1])
    euclid = RBFPolicy(3, LOW, HIGH, centers=centers, lengthscale=0.5)
    for pol in (periodic, euclid):
        pol.randomize(torch.Generator().manual_seed(5), scale=2.0)
    x = torch.rand(50, 3, generator=g, dtype=torch.float64) * 2 - 1
    turn = torch.tensor([0.0, 2 * torch.pi, 0.0], dtype=torch.float64)
    with torch.no_grad():
        assert torch.allclose(periodic(x + turn), periodic(x), atol=1e-12)
        assert (periodic(x + turn.roll(1)) - periodic(x)).abs().max() > 1e-2
        assert (euclid(x + turn) - euclid(x)).abs().max() > 1e-2


def test_rbf_basis_equals_the_direct_distance_form():
    """phi_i(x) = exp(-sum_k delta_k^2 / (2 l_k^2)), delta_k the chord 2 sin((y_k - c_k)/2)
    of an angle and y_k - c_k otherwise, computed centre by centre (read inputs 0 and 2,
    input 2 an angle, two lengthscales); and two values by hand: 1 at a centre, and
    exp(-(2 / l)^2 / 2) half a turn away in the angle."""
    g = torch.Generator().manual_seed(6)
    centers = torch.rand(7, 2, generator=g, dtype=torch.float64) * 6 - 3
    ls = torch.tensor([0.7, 1.3], dtype=torch.float64)
    pol = RBFPolicy(3, LOW, HIGH, centers=centers, lengthscale=ls, periodic=[2], features=[0, 2])
    x = torch.rand(4, 5, 3, generator=g, dtype=torch.float64) * 16 - 8
    direct = torch.empty(4, 5, 7, dtype=torch.float64)
    for i, (c0, c2) in enumerate(centers):
        d0 = (x[..., 0] - c0) / ls[0]
        d2 = 2 * torch.sin((x[..., 2] - c2) / 2) / ls[1]
        direct[..., i] = torch.exp(-0.5 * (d0**2 + d2**2))
    assert torch.allclose(pol.basis(x), direct, rtol=1e-12, atol=1e-14)
    at = torch.tensor([[centers[3, 0], 9.0, centers[3, 1] + torch.pi]], dtype=torch.float64)
    assert pol.basis(at)[0, 3].item() == pytest.approx(torch.exp(-0.5 * (2 / ls[1]) ** 2).item())
    at[0, 2] -= torch.pi
    assert pol.basis(at)[0, 3].item() == pytest.approx(1.0, abs=1e-14)


def test_rbf_basis_follows_its_centres_when_they_change():
    """The centre terms are cached: after the centres change in place, or arrive by
    ``load_state_dict``, the basis must be that of a policy built with the new centres;
    a change to the caller's tensor must not reach the policy."""
    g = torch.Generator().manual_seed(7)
    centers = torch.rand(5, 2, generator=g, dtype=torch.float64) * 6 - 3
    x = torch.rand(3, 3, generator=g, dtype=torch.float64) * 6 - 3

    def rbf(c):
        return RBFPolicy(3, LOW, HIGH, centers=c, lengthscale=0.8, periodic=[2], features=[0, 2])

    caller = centers.clone()
    pol = rbf(caller)
    before = pol.basis(x)
    caller.add_(1.0)  # the caller's tensor: the policy holds its own copy
    assert torch.equal(pol.basis(x), before)
    with torch.no_grad():
        pol.centers.mul_(0.5)
    assert torch.equal(pol.basis(x), rbf(0.5 * centers).basis(x))
    pol.load_state_dict(rbf(centers).state_dict())
    assert torch.equal(pol.basis(x), before)


def test_default_rbf_agent_covers_the_state_box_with_periodic_angles():
    """`agent_policy(task, "rbf")` (what `planner.policy = "rbf"` builds): centres in the
    state box (angles in [-pi, pi)), the pendulum's angle periodic, a record round trip."""
    from gp_rhc.policies import policy_from_record, policy_record

    task = make("pendulum", variant="paper_code")
    pol = agent_policy(task, "rbf").randomize(torch.Generator().manual_seed(0))
    assert pol.options["periodic"] == [0] and pol.centers.shape == (100, 2)
    assert (pol.centers[:, 0].abs() <= torch.pi).all()
    assert (pol.centers[:, 1].abs() <= task.state_high[1]).all()
    assert pol.centers[:, 1].std() > 0.2 * task.state_high[1]  # spread, not clustered
    x = torch.tensor([[0.3, 1.0]], dtype=torch.float64)
    copy = policy_from_record(policy_record(pol))
    with torch.no_grad():
        assert torch.equal(copy(x), pol(x))
        assert torch.allclose(pol(x + torch.tensor([2 * torch.pi, 0.0])), pol(x), atol=1e-12)
    assert make_policy("rbf", 2, [-1.0], [1.0], centers=[[0.0, 0.0]], lengthscale=[1.0, 2.0])
    with pytest.raises(ValueError, match="lengthscale"):
        make_policy("rbf", 2, [-1.0], [1.0], centers=[[0.0, 0.0]], lengthscale=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="periodic"):
        make_policy("rbf", 2, [-1.0], [1.0], centers=[[0.0, 0.0]], lengthscale=1.0, periodic=[2])


def test_rbf_agent_of_the_observation_pendulum_reads_only_what_it_observes():
    """On pendulum_observation the agent sees (o_th, o_thdot) only: changing the true
    state (components 2, 3) leaves the RBF agent's action unchanged, changing the
    observation does not; the observed angle is periodic; an MLP is refused by name."""
    task = make("pendulum_observation")
    pol = agent_policy(task, "rbf").randomize(torch.Generator().manual_seed(0), scale=0.3)
    assert pol.options["features"] == [0, 1] and pol.options["periodic"] == [0]
    assert pol.centers.shape == (100, 2)
    s = torch.tensor([[0.4, 1.0, 0.2, -3.0]], dtype=torch.float64)
    with torch.no_grad():
        other_truth = s + torch.tensor([0.0, 0.0, 1.5, 2.0])
        assert torch.equal(pol(other_truth), pol(s))
        assert (pol(s + torch.tensor([0.0, 0.7, 0.0, 0.0])) - pol(s)).abs().max() > 1e-3
        turn = torch.tensor([2 * torch.pi, 0.0, 0.0, 0.0])
        assert torch.allclose(pol(s + turn), pol(s), atol=1e-12)
    with pytest.raises(ValueError, match="affine and RBF"):
        agent_policy(task, "mlp")
