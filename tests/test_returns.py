"""Monte Carlo returns, batch cuts and advantage normalisation, against hand-computed figures."""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule

from uav_snn_rl.objectives import (
    MonteCarloReturn,
    NormalizedReturns,
    RunningAdvantageNorm,
    discounted_returns,
    normalize_advantage,
)


def test_discounted_returns_restart_after_done():
    r = torch.tensor([1.0, 2.0, 3.0, 4.0, 5.0]).reshape(1, 5, 1)
    d = torch.tensor([False, True, False, False, True]).reshape(1, 5, 1)
    out = discounted_returns(r, d, 0.5).flatten().tolist()
    assert out == pytest.approx([1 + 0.5 * 2, 2, 3 + 0.5 * 4 + 0.25 * 5, 4 + 0.5 * 5, 5])


def test_paper_return_matches_reference_loop():
    torch.manual_seed(0)
    rewards = torch.randn(40)
    expected, running = [], 0.0
    for rew in reversed(rewards.tolist()):  # the reference implementation's compute_returns
        running = rew + 0.99 * running
        expected.append(running)
    expected.reverse()
    done = torch.zeros(1, 40, 1, dtype=torch.bool)
    done[0, -1] = True
    out = discounted_returns(rewards.reshape(1, 40, 1), done, 0.99).flatten()
    torch.testing.assert_close(out, torch.tensor(expected), rtol=1e-5, atol=1e-4)


class ConstValue(torch.nn.Module):
    def __init__(self, v):
        super().__init__()
        self.v = v

    def forward(self, obs):
        return torch.full((*obs.shape[:-1], 1), self.v)


def batch(done_last: bool):
    T = 4
    done = torch.zeros(1, T, 1, dtype=torch.bool)
    done[0, 1] = True
    done[0, -1] = done_last
    return TensorDict(
        {
            "observation": torch.zeros(1, T, 2),
            "next": {
                "observation": torch.zeros(1, T, 2),
                "reward": torch.ones(1, T, 1),
                "done": done,
                "terminated": done.clone(),
            },
        },
        [1, T],
    )


def critic(v=10.0):
    return TensorDictModule(ConstValue(v), in_keys=["observation"], out_keys=["state_value"])


def test_bootstrap_at_batch_cut():
    td = batch(done_last=False)
    MonteCarloReturn(gamma=0.5, value_network=critic(), batch_cut="bootstrap", average_adv=False)(td)
    # steps 2,3 form an unfinished tail: R3 = 1 + 0.5*V = 6, R2 = 1 + 0.5*6 = 4
    assert td["value_target"].flatten().tolist() == pytest.approx([1.5, 1.0, 4.0, 6.0])
    assert td["advantage"].flatten().tolist() == pytest.approx([-8.5, -9.0, -6.0, -4.0])


def test_drop_at_batch_cut_marks_tail_invalid():
    td = batch(done_last=False)
    MonteCarloReturn(gamma=0.5, value_network=critic(), batch_cut="drop", average_adv=False)(td)
    assert td["mc_valid"].flatten().tolist() == [True, True, False, False]
    assert td["value_target"].flatten().tolist() == pytest.approx([1.5, 1.0, 1.5, 1.0])


def test_normalisation_population_std_and_centring_only():
    adv = torch.tensor([1.0, 2.0, 3.0, 4.0])
    out = normalize_advantage(adv)
    std = torch.tensor(1.25).sqrt()  # population std of 1..4
    torch.testing.assert_close(out, (adv - 2.5) / (std + 1e-8))
    flat = torch.full((5,), 3.0) + torch.tensor([0, 1e-8, 0, 0, 0])
    assert torch.equal(normalize_advantage(flat), flat - flat.mean())


def test_bad_options():
    with pytest.raises(ValueError, match="batch_cut"):
        MonteCarloReturn(gamma=0.9, value_network=critic(), batch_cut="maybe")
    with pytest.raises(ValueError, match="gamma"):
        MonteCarloReturn(gamma=1.5, value_network=critic())


def test_monte_carlo_return_equals_torchrls_td1_and_reward2go_where_both_apply():
    # TD(1) is the Monte Carlo return bootstrapped at the batch cut; TorchRL's estimator bootstraps truncated
    # steps too, where the paper's return stops, so the episodes here end by termination (done == terminated)
    from torchrl.objectives.value import TD1Estimator
    from torchrl.objectives.value.functional import reward2go

    torch.manual_seed(3)
    B, T = 4, 12
    critic = TensorDictModule(torch.nn.Linear(2, 1), in_keys=["observation"], out_keys=["state_value"])
    done = torch.zeros(B, T, 1, dtype=torch.bool)
    done[0, 4] = done[0, 9] = done[1, -1] = done[2, 6] = True  # row 3 never ends: cut by the batch
    td = TensorDict(
        {
            "observation": torch.randn(B, T, 2),
            "next": {
                "observation": torch.randn(B, T, 2),
                "reward": torch.randn(B, T, 1),
                "done": done,
                "terminated": done.clone(),
                "truncated": torch.zeros_like(done),
            },
        },
        [B, T],
    )
    ours = MonteCarloReturn(gamma=0.97, value_network=critic, average_adv=False)(td.clone())
    theirs = TD1Estimator(gamma=0.97, value_network=critic, deactivate_vmap=True)(td.clone())
    torch.testing.assert_close(ours["value_target"], theirs["value_target"])
    torch.testing.assert_close(ours["advantage"], theirs["advantage"])
    # rows 0-2 end inside the batch: there the return is TorchRL's reward-to-go
    ends = td[:3]
    torch.testing.assert_close(
        ours["value_target"][:3][..., :7, :], reward2go(ends["next", "reward"], ends["next", "done"], 0.97)[..., :7, :]
    )


def adv_batch(values, valid=None):
    td = TensorDict({"advantage": torch.tensor(values).reshape(1, -1, 1)}, [1, len(values)])
    if valid is not None:
        td.set("mc_valid", torch.tensor(valid).reshape(1, -1))
    return td


def test_running_norm_first_batch_is_the_batch_normalisation():
    values = [1.0, 2.0, 3.0, 4.0]
    out = RunningAdvantageNorm(decay=0.9)(adv_batch(values))["advantage"].flatten()
    torch.testing.assert_close(out, normalize_advantage(torch.tensor(values)))


def test_running_norm_keeps_the_sign_of_a_batch_that_beat_the_running_mean():
    norm = RunningAdvantageNorm(decay=0.9)
    for _ in range(20):  # many batches centred on 0 with std 1
        norm(adv_batch([-1.0, 1.0]))
    out = norm(adv_batch([2.0, 3.0]))["advantage"].flatten()
    assert (out > 0).all()  # the batch's own normalisation would make 2.0 negative
    # mean and second moment: EMAs with Adam's bias correction, this batch included
    n, d = 21, 0.9
    w = torch.tensor([(1 - d) * d ** (n - 1 - k) for k in range(n)], dtype=torch.float64)
    m = torch.tensor([0.0] * 20 + [2.5], dtype=torch.float64)
    s = torch.tensor([1.0] * 20 + [6.5], dtype=torch.float64)
    mean = (w * m).sum() / (1 - d**n)
    std = ((w * s).sum() / (1 - d**n) - mean**2).sqrt()
    torch.testing.assert_close(out, ((torch.tensor([2.0, 3.0], dtype=torch.float64) - mean) / (std + 1e-8)).float())


def test_running_norm_reads_only_valid_steps_and_round_trips_its_state():
    norm = RunningAdvantageNorm(decay=0.5)
    norm(adv_batch([1.0, 3.0, 1000.0], valid=[True, True, False]))
    assert float(norm.mean) == pytest.approx(0.5 * 2.0)  # the tail left out of the moments
    again = RunningAdvantageNorm(decay=0.5)
    again.load_state_dict(norm.state_dict())
    a, b = norm(adv_batch([0.0, 5.0])), again(adv_batch([0.0, 5.0]))
    assert torch.equal(a["advantage"], b["advantage"])
    with pytest.raises(ValueError, match="decay"):
        RunningAdvantageNorm(decay=1.0)


def test_normalized_returns_runs_the_estimator_then_the_norm():
    td = batch(done_last=True)
    est = MonteCarloReturn(gamma=0.5, value_network=critic(), average_adv=False)
    out = NormalizedReturns(est, RunningAdvantageNorm())(td)
    adv = torch.tensor([1.5, 1.0, 1.5, 1.0]) - 10.0  # the returns of test_bootstrap_at_batch_cut, both ends done
    torch.testing.assert_close(out["advantage"].flatten(), normalize_advantage(adv))
