"""Training: ORCA demonstrations, imitation, and TD value learning with a replay memory."""
