# Linear decay from `start` to `end` over `frames` collected frames, then constant.
defaults:
  - schema
  - _self_
name: linear
schedule: linear
start: 1.0
end: 0.05
frames: 500000
