# `qnav export`: a brain as an ONNX or TorchScript file for a robot (`brain=... format=onnx output=brain.onnx`).
defaults:
  - export_schema
  - hydra: default
  - _self_
