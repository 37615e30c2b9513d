"""PPO training of the learned allocators (CapAM, BiG-CAM) with stable-baselines3.

- :mod:`mrta.rl.envs`: the training env (observations for the networks, BiG-CAM's weight
  actions, exact save / restore of the episodes in progress);
- :mod:`mrta.rl.policies`: the SB3 actor-critic policies over the padded Dict observations;
- :mod:`mrta.rl.ppo`: PPO with micro-batched gradient accumulation;
- :mod:`mrta.rl.train`: the training loop behind ``mrta train`` (progress, curve, checkpoints,
  resume, Ctrl-C);
- :mod:`mrta.rl.expert`: the warm start from BiG-MRTA's decisions and weights;
- :mod:`mrta.rl.checkpoint`: the checkpoint file format (no pickle code execution).

Only :mod:`mrta.rl.policies`, :mod:`mrta.rl.ppo` and :mod:`mrta.rl.train` import
stable-baselines3; the plugins need only torch and :mod:`mrta.rl.checkpoint`.
"""
