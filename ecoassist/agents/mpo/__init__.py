"""MPO (Abdolmaleki et al. 2018) with Retrace critic targets, for Box, Discrete and hybrid Tuple/Dict
action spaces (Neunert et al. 2020), after the paper's agent (section 2): acting (policy.py),
learning (learner.py), the training loop (training.py), composed with the replays and checkpoints
into `MPOAgent` (agent.py)."""

from ecoassist.agents.mpo.agent import MPOAgent
from ecoassist.agents.mpo.config import MPOConfig
from ecoassist.agents.mpo.learner import MPOLearner
from ecoassist.agents.mpo.policy import MPOPolicy
from ecoassist.agents.mpo.replay import SequenceBatch, SequenceReplay

__all__ = ["MPOAgent", "MPOConfig", "MPOLearner", "MPOPolicy", "SequenceBatch", "SequenceReplay"]
