"""Deployment: the trained assistant (observation, actor, action hold, gear mask, baseline, ECBF) as
an FMI 2.0 co-simulation FMU in C99 + libm, its checks, and a Controller that runs it in our world;
the actor alone as ONNX (onnx.py). The interface (variables, units) is `interface.py`, written once
for the modelDescription, the C and the README's table."""
