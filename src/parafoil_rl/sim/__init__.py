"""The simulated world: vehicle dynamics, scenarios, reward, and the environment's two faces."""
