"""The car-following world: drive cycles and scenarios (lead vehicle, events), the driver's demand,
the step loop over a plant (`car_following`), the controllers that act in it, the reward and the
metrics, the episode runner and its trace, and the gymnasium env with its policy adapter."""
