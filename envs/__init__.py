"""Shared, tested code of the project: message corpora, the message VAE and the ``MessageEncoder``.

Import what you need from the submodules (``envs.messages``, ``envs.vae``, ``envs.encoder``);
``MessageEncoder`` is re-exported here lazily so that importing ``envs`` stays cheap.
"""


def __getattr__(name):
    if name == "MessageEncoder":
        from envs.encoder import MessageEncoder

        return MessageEncoder
    raise AttributeError(f"module 'envs' has no attribute {name!r}")


__all__ = ["MessageEncoder"]
