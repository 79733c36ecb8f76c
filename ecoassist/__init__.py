"""EcoAssist: safe reinforcement-learning eco driver assistance for trucks, over an FMI 2.0 plant.

Importing it registers the car-following task with gymnasium as `EcoAssist/TruckFollowing-v0`
(ecoassist/envs). The entry point is a string, so the env's modules load at `gym.make`, not here
(gymnasium 1.x discovers third-party envs only by such an import; its entry-point plugins are gone).
"""

import gymnasium

__version__ = "0.1.0"
TRUCK_FOLLOWING_ID = "EcoAssist/TruckFollowing-v0"

if TRUCK_FOLLOWING_ID not in gymnasium.registry:  # a reload would warn that it overrides the id
    gymnasium.register(TRUCK_FOLLOWING_ID, entry_point="ecoassist.envs.truck_following:make_truck_following")
