"""ul14tools: build, score and compare UAV-to-satellite "finding a point with an image" localisation."""

__version__ = "0.1.0"
