"""Estimators: one per file. ``forward`` traces photons from the light to the detectors."""
