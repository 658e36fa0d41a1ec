"""Tools on top of the envs and policies: the rollout runner (:mod:`~vservo_gym.tools.rollout`),
evaluation, the precision study, the paper's reproduction, the demo, the CLI and atomic
file writing."""
