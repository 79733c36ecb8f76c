"""EcoAssist: safe reinforcement-learning eco driver assistance for trucks, over an FMI 2.0 plant."""

__version__ = "0.1.0"
