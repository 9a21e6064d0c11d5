"""urlb_jax: the core of the URLB port (config, networks, replay, pipeline, checkpoints, evaluation)."""
