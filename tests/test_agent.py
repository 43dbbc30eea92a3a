"""Agent.act / Agent.observe with fake predictors, motivation and actuation: who is called, in
which order, on what (the time step of docs/architecture.md, "One time step")."""

from __future__ import annotations

import torch

from selfdev_torch.agent import Agent
from selfdev_torch.predictors.base import Devices
from selfdev_torch.rng import AgentRNG
from selfdev_torch.types import MOTIVATION

A = 2
MOTOR = torch.tensor([[-3.0, 3.0], [-3.0, 3.0]])
SENSORY = torch.tensor([[-10.0, 10.0], [-10.0, 10.0], [-90.0, 90.0], [-45.0, 45.0]])


class Log(list):
    def add(self, *entry):
        self.append(entry)


class FakePredictor:
    """Records each call; predicts zeros, reports error 0.25, and counts its state up by one."""

    def __init__(self, name, log, out_dim):
        self.name, self.log, self.out_dim = name, log, out_dim

    def initial_state(self, agents):
        return torch.zeros(agents, 1)

    def predict(self, x, state):
        self.log.add(f"{self.name}.predict", x.clone(), state.clone())
        return torch.zeros(*x.shape[:2], self.out_dim), (state + 1)[:, None].expand(-1, x.shape[1], -1)

    def learn(self, x, target, state):
        self.log.add(f"{self.name}.learn", x.clone(), target.clone(), state.clone())
        return torch.full((x.shape[0],), 0.25), state + 10


class FakeMotivation:
    predictability_from = "error"
    variables = MOTIVATION  # the paper's six, no extra variable
    needs_disagreement = False

    def __init__(self, log):
        self.log = log

    def reset(self, agents, s):
        self.log.add("motivation.reset", s.clone())
        return torch.full((agents, 6), 0.5)

    def update(self, sm, s_next, error_s, uncertainty=None, spread=None):
        assert uncertainty is None and spread is None  # eq 4's error is Πs's; no ensemble
        self.log.add("motivation.update", sm.clone(), s_next.clone(), error_s.clone())
        return torch.full((sm.shape[0], 6), 0.75)


class FakeActuation:
    """Chooses the normalised command (1, 0.5) for every agent, expected reward 2."""

    reachable = False  # the agent gives no bounds of the head's reach

    def __init__(self, log):
        self.log = log

    def act(self, s, motiv, predictors, states, rng, bounds):
        assert bounds is None
        self.log.add("actuation.act", s.clone(), motiv.clone(), states.m.clone())
        return torch.tensor([[1.0, 0.5]]).expand(s.shape[0], 2), torch.full((s.shape[0],), 2.0)


def agent_and_log():
    log = Log()
    factories = Devices(
        *(
            lambda agents, i, o, rng, device, name=name: FakePredictor(name, log, o)
            for name in ("m", "s", "motiv")
        )
    )
    rng = AgentRNG.for_population(0, A)
    return Agent(factories, FakeMotivation(log), FakeActuation(log), MOTOR, SENSORY, rng), log


def test_one_step_in_order():
    agent, log = agent_and_log()
    s0 = torch.tensor([[0.0, 0.0, 0.0, 0.0], [10.0, -10.0, 90.0, -45.0]])
    agent.reset(s0)
    assert [e[0] for e in log] == ["motivation.reset"]
    torch.testing.assert_close(log[0][1], torch.tensor([[0.5, 0.5, 0.5, 0.5], [1.0, 0.0, 1.0, 0.0]]))
    log.clear()

    # t = 0: no SM(t-1) yet: the actuation chooses, Πm has nothing to learn (error 1)
    command, expected, error_m = agent.act()
    assert [e[0] for e in log] == ["actuation.act"]
    torch.testing.assert_close(command, torch.tensor([[3.0, 0.0]]).expand(A, 2))  # (1, 0.5) in degrees
    assert torch.equal(expected, torch.full((A,), 2.0)) and torch.equal(error_m, torch.ones(A))
    log.clear()

    # observe S(1): Πs learns SM(0) -> S(1), the motivation updates on Πs's error, then Πmotiv learns
    s1 = torch.zeros(A, 4)
    motiv, error_s, error_motiv = agent.observe(s1)
    assert [e[0] for e in log] == ["s.learn", "motivation.update", "motiv.learn"]
    sm0 = torch.cat([torch.tensor([[1.0, 0.5]]).expand(A, 2), log[0][1][:, 2:]], dim=-1)
    torch.testing.assert_close(log[0][1], sm0)  # SM(0) = [M(0), S(0)] normalised
    torch.testing.assert_close(log[0][2], torch.full((A, 4), 0.5))  # S(1) normalised
    assert torch.equal(log[1][3], torch.full((A,), 0.25))  # Πs's error is the motivation's ε
    torch.testing.assert_close(log[2][2], torch.full((A, 6), 0.75))  # Πmotiv's target: Motiv(1)
    assert torch.equal(motiv, torch.full((A, 6), 0.75)) and torch.equal(error_s, error_motiv)
    log.clear()

    # t = 1: Πm's state is advanced over SM(0) first, the actuation sees that state, then Πm
    # learns SM(0) -> M(1) from its state before the advance
    agent.act()
    assert [e[0] for e in log] == ["m.predict", "actuation.act", "m.learn"]
    torch.testing.assert_close(log[0][1][:, 0], sm0)
    assert torch.equal(log[1][3], torch.ones(A, 1))  # advanced state: initial 0 + 1
    torch.testing.assert_close(log[2][1], sm0)
    torch.testing.assert_close(log[2][2], torch.tensor([[1.0, 0.5]]).expand(A, 2))  # M(1) normalised
    assert torch.equal(log[2][3], torch.zeros(A, 1))
