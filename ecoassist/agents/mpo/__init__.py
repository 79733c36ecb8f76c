"""MPO (Abdolmaleki et al. 2018) with Retrace critic targets, for Box, Discrete and hybrid Tuple/Dict
action spaces (Neunert et al. 2020), after the paper's agent (section 2)."""

from ecoassist.agents.mpo.agent import MPOAgent
from ecoassist.agents.mpo.config import MPOConfig
from ecoassist.agents.mpo.replay import SequenceBatch, SequenceReplay

__all__ = ["MPOAgent", "MPOConfig", "SequenceBatch", "SequenceReplay"]
