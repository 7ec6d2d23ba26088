"""Online residual RL: the residual action, the DrQ-v2 (DDPG) learner, its replay buffer."""
