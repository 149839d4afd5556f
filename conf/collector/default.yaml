# B worlds stepped together; frames_per_batch = B x steps per world, per collector batch.
defaults:
  - schema
  - _self_
