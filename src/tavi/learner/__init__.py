"""Online residual RL: the agent interface, the learner-agnostic trainer, the learners (DrQ-v2, held offset, two
level), the residual action and the policy inputs."""
