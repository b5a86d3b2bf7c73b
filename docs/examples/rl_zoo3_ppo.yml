# rl-zoo3 hyperparameters for afo-gym (docs/ecosystem.md): PPO on the observer's estimates.
# A starting point, not a tuned set; `-n` on the command line overrides n_timesteps.
AFO-HalfCar-v0:
  n_timesteps: 200000
  policy: MlpPolicy
  n_envs: 4
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  normalize: true
AFO-MassSpringDamper-v0:
  n_timesteps: 200000
  policy: MlpPolicy
  n_envs: 4
  n_steps: 256
  batch_size: 256
  n_epochs: 5
  normalize: true
