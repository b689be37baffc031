"""Shared, tested code of the project: message corpora, the message VAE, the ``MessageEncoder``, the
environments and the communication wrapper.

Import what you need from the submodules (``envs.messages``, ``envs.vae``, ``envs.encoder``,
``envs.lander``, ``envs.merge`` and its fast highway-env pieces ``envs.highway_fast``, ``envs.comm``,
``envs.wrappers``, ``envs.sweep`` for training sweeps on Ray; ``envs.checkpoint``, ``envs.manifest`` and ``envs.cli``
for damaged or foreign files and bad input); ``envs.encoder.MessageEncoder`` turns messages into latents.
Importing ``envs`` (or any submodule) registers the environments with Gymnasium; it imports nothing else, so it
stays cheap.
"""

from gymnasium.envs.registration import register, registry

if "DangerZoneLander-v0" not in registry:
    register(id="DangerZoneLander-v0", entry_point="envs.lander:DangerZoneLander", max_episode_steps=600)
if "SideMerge-v0" not in registry:
    register(id="SideMerge-v0", entry_point="envs.merge:SideMergeEnv", max_episode_steps=256)
