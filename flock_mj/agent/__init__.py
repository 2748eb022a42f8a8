"""Flocking-DDPG (Table 1): one actor, one critic and one replay memory shared by every UAV."""
