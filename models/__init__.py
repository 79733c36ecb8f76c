"""What the world is: the symbolic truck, its parameters and data."""
