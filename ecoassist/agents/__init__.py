"""Learning agents. `ecoassist.agents.mpo`: MPO for Box, Discrete and hybrid (Tuple/Dict) action spaces."""
