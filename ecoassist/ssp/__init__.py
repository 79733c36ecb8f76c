"""The system file: the car-following scenario as an FMU (lead on its cycle, radar, road grade, the
driver's IDM), an SSP 1.0 package that connects it with the plant FMU and an assistant FMU, and the
small co-simulation master that runs such a package as our world loop does."""
