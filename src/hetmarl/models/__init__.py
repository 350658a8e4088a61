"""Models: the agent-dimension layer, message passing and the actor-critic families."""

from hetmarl.models.layers import AgentLinear, AgentMLP
from hetmarl.models.policy import MODELS, ActorCritic, Family, build_model, check_model_config

__all__ = ["MODELS", "ActorCritic", "AgentLinear", "AgentMLP", "Family", "build_model", "check_model_config"]
