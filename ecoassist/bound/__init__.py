"""The optimal-control bound: the most fuel-efficient gear and torque schedule any controller could
drive on one episode, with the driver's IDM in the loop, the truck's limits and the ECBF rows.

Tier A (`dp`): dynamic programming over gear x shift phase x (speed, gap) on the agent's 0.5 s grid,
the tracking weight swept (`front`) for the MPG vs a_rms Pareto front; re-simulated on the FMU
behind the ECBF filter (`resim`) for an achievable schedule.
"""
