"""The brain as an MLflow model ("models from code": MLflow stores this file, never a pickle).

`mlflow.pyfunc.load_model(uri).predict(observations)` gives greedy actions; qnav itself reads the model's
`artifacts/brain` folder (brain.json + brain.safetensors) through `qnav.agents.brain.load_brain`.
"""

from __future__ import annotations

import mlflow
import numpy as np


class BrainModel(mlflow.pyfunc.PythonModel):
    """observations (B, obs_dim) float32 -> greedy actions (B,) int64: 0 left, 1 right, 2 forward, 3 backward."""

    def load_context(self, context) -> None:
        from qnav.agents.brain import load_brain

        self.brain = load_brain(context.artifacts["brain"])

    def predict(self, context, model_input: np.ndarray, params=None) -> np.ndarray:
        import torch

        observations = torch.as_tensor(np.asarray(model_input, dtype=np.float32))
        return self.brain.act(observations).numpy()


mlflow.models.set_model(BrainModel())
