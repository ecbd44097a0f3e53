//! Training: configs, environment samplers, the rollout with its tape, back-propagation through time, Algorithm 1, checkpoints.
