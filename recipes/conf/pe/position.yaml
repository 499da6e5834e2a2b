# @package _global_
# Lifted 2D positional embeddings, plane construction "position" (models/lifting.py).
policy:
  encoder:
    positional_embedding: lifted
    lifting: position
