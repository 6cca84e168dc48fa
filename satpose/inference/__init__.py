"""Inference: detect -> crop -> networks -> decode, with a PyTorch or ONNX Runtime backend;
the predictor over image files; ONNX export."""
