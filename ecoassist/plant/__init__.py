"""The plant seam: `Plant` with canonical signals, and `FmuPlant` over any FMI 2.0 co-simulation FMU."""

from ecoassist.plant.base import Plant, PlantInfo
from ecoassist.plant.fmu_plant import FmuPlant
from ecoassist.plant.signal_map import SignalMap
from ecoassist.plant.signals import PlantOutputs

__all__ = ["FmuPlant", "Plant", "PlantInfo", "PlantOutputs", "SignalMap"]
