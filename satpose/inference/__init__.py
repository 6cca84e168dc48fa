"""Inference: detect -> crop -> networks -> decode, with a PyTorch or ONNX Runtime backend;
one way to load a model (a shipped model's name, a run or an export folder:
:mod:`satpose.inference.load`); the predictor over image files; ONNX export."""
