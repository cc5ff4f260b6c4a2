"""Learning: networks, the DDPG/TD3/ITD3 learner, the replay buffer, the training loop, checkpoints."""
