"""Neural building blocks of the learned allocators (needs torch: ``pip install mrta[rl]``).

- :mod:`mrta.nn.gcaps`: graph capsule (GCAPS) layers and encoders;
- :mod:`mrta.nn.attention`: masked multi-head attention and the attention (pointer) decoder;
- :mod:`mrta.nn.inputs`: the model inputs (from a padded observation or from a state).

These are the shared blocks; the networks themselves live in their plugins (CapAM in
``mrta_plugins.capam.network``, BiG-CAM in ``mrta_plugins.bigcam.network``). Every module here
is batched, masked (padding and dead tasks), size-agnostic (any N_T, N_R) and
permutation-equivariant in tasks and robots. The core of mrta never imports this package.
"""

from mrta.nn.attention import AttentionDecoder, MultiHeadAttention
from mrta.nn.gcaps import GCAPSEncoder, GCAPSLayer

__all__ = ["AttentionDecoder", "GCAPSEncoder", "GCAPSLayer", "MultiHeadAttention"]
