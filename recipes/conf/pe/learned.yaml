# @package _global_
# Newly learned positional embeddings (an MLP on the token centres; no 2D prior).
policy:
  encoder:
    positional_embedding: learned
