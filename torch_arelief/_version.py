"""The library's version, in one place (``pyproject.toml`` reads it; the checkpoints and ONNX models record it)."""

__version__ = "0.2.0"
