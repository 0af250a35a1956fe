"""Turning a scene and an instruction into p(target) per region (Scorer), reading attention
maps, and the paper's evaluation with its predictions file. Imports model and data."""
