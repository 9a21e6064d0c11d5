"""DDPG / DrQ-v2 backbone and the eight URLB unsupervised methods."""
