# @package _global_
# Lifted 2D positional embeddings, plane construction "mirror" (models/lifting.py).
policy:
  encoder:
    positional_embedding: lifted
    lifting: mirror
