"""Neural building blocks of the learned allocators (needs torch: ``pip install mrta[rl]``).

- :mod:`mrta.nn.gcaps`: graph capsule (GCAPS) layers and encoders;
- :mod:`mrta.nn.attention`: masked multi-head attention and the attention (pointer) decoder;
- :mod:`mrta.nn.inputs`: the model inputs (from a padded observation or from a State);
- :mod:`mrta.nn.capam` and :mod:`mrta.nn.bigcam`: the CapAM policy and the BiG-CAM incentive
  networks, shared by the training code (:mod:`mrta.rl`) and the plugins.

Every module here is batched, masked (padding and dead tasks), size-agnostic (any N_T, N_R) and
permutation-equivariant in tasks and robots. The core of mrta never imports this package.
"""

from mrta.nn.attention import AttentionDecoder, MultiHeadAttention
from mrta.nn.gcaps import GCAPSEncoder, GCAPSLayer

__all__ = ["AttentionDecoder", "GCAPSEncoder", "GCAPSLayer", "MultiHeadAttention"]
