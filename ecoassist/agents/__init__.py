"""Learning agents. `ecoassist.agents.mpo`: MPO for Box, Discrete and hybrid (Tuple/Dict) action spaces;
`ecoassist.agents.behaviour_cloning`: demonstrations, cloning them, starting at a reference."""
