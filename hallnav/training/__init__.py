"""The perception network: model, datasets, training, evaluation, active learning, export."""
