"""The belief-encoder state estimator: training pipeline and the exported artefact (later issues)."""
