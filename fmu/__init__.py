"""How the plant is packaged: the FMI 2.0 co-simulation runtime and the FMU builder."""
