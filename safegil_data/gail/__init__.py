"""GAIL (Ho and Ermon, 2016) as a training method: ``config`` (its settings) and ``trainer`` (PPO on the
discriminator's reward in the system's world, with torchrl's losses)."""
