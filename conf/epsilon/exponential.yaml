# Exponential decay: end + (start - end) * exp(-frames_so_far / frames).
defaults:
  - schema
  - _self_
name: exponential
schedule: exponential
start: 1.0
end: 0.05
frames: 200000
