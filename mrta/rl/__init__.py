"""PPO training of learned allocators with stable-baselines3; no model is named here.

- :mod:`mrta.rl.learned`: :class:`~mrta.rl.learned.LearnedModel`, what a plugin registers
  (``register_learned``) so that ``mrta train NAME`` trains it: network, SB3 policy, action
  kind, warm-start loss (CapAM and BiG-CAM are plugins: ``mrta_plugins.capam``,
  ``mrta_plugins.bigcam``);
- :mod:`mrta.rl.envs`: the training env (observations for the networks, ``"task"`` or
  ``"bigraph"`` actions, exact save / restore of the episodes in progress);
- :mod:`mrta.rl.policies`: :class:`~mrta.rl.policies.NetworkPolicy`, an SB3 actor-critic
  policy that is one network;
- :mod:`mrta.rl.ppo`: PPO with micro-batched gradient accumulation;
- :mod:`mrta.rl.train`: the training loop behind ``mrta train`` (progress, curve, checkpoints,
  resume, Ctrl-C);
- :mod:`mrta.rl.expert`: the warm start from BiG-MRTA's decisions and weights;
- :mod:`mrta.rl.checkpoint`: the checkpoint file format (no pickle code execution, every size
  checked before allocating).

Only :mod:`mrta.rl.policies`, :mod:`mrta.rl.ppo` and :mod:`mrta.rl.train` import
stable-baselines3; playing a trained model needs only torch and :mod:`mrta.rl.checkpoint`.
"""
