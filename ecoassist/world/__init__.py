"""The car-following world: drive cycles and scenarios (lead vehicle, events), the driver's demand,
the step loop over a plant (`car_following`), the controllers that act in it, the reward and the
metrics, the episode runner and what an episode leaves on disk (`trace`: its identity and the trace
columns), and the gymnasium env with its policy adapter."""
