"""Control in imagination (DESIGN 3.5, paper Sec. IV-D): returns, actor-critic, price, and
planning over the twin at evaluation."""

from .actor_critic import (
    Actor,
    ControlParams,
    Critic,
    ImaginationAC,
    ReturnScale,
    gaussian_entropy,
    imagine,
    squashed_entropy,
)
from .planning import PlanParams, plan, sequence_returns
from .returns import (
    dinkelbach_price,
    discounted_return,
    gae,
    lambda_return,
    replay_lambda_return,
)

__all__ = ["Actor", "ControlParams", "Critic", "ImaginationAC", "PlanParams", "ReturnScale",
           "dinkelbach_price", "discounted_return", "gae", "gaussian_entropy", "imagine",
           "lambda_return", "plan", "replay_lambda_return", "sequence_returns",
           "squashed_entropy"]
