""":class:`FCNPredictor`: a trained DeepGCN with the input spec it was trained with, applied
to configurations (positions, radii, box, Lees-Edwards shift) or to prebuilt graphs.

Predictions whose logits are not finite (damaged or diverged weights) raise
:class:`~fcn_gnn.model_folder.ModelFolderError` instead of returning labels."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import torch

from fcn_env.geometry import half_turn
from fcn_gnn.dataset import half_turned_configuration
from fcn_gnn.inference import concat_logits, torch_device
from fcn_gnn.model_folder import ModelFolderError, input_spec, load_model

__all__ = ["FCNPredictor"]


class FCNPredictor:
    """A trained DeepGCN with the graph settings it was trained with.

    ``FCNPredictor.load(model_dir)`` reads a model folder (:mod:`fcn_gnn.model_folder`);
    :meth:`predict` / :meth:`predict_proba` label one configuration (positions, radii, box,
    Lees-Edwards shift) per particle: ``True`` = the particle has at least one frictional
    contact.  The model predicts node labels only (no per-edge probabilities).

    ``graph_kwargs`` is an :class:`fcn_gnn.graphs.InputSpec` or a dict of its keys; the
    predictor keeps both forms (:attr:`spec`, and :attr:`graph_kwargs` as a model folder
    stores it).
    """

    def __init__(self, model, graph_kwargs, meta: dict | None = None,
                 model_dir=None, device="cpu"):
        self.spec = input_spec(graph_kwargs, "FCNPredictor")
        self.graph_kwargs = self.spec.kwargs()
        self.meta = dict(meta or {})
        self.model_dir = None if model_dir is None else Path(model_dir)
        self.device = torch_device(device)
        try:
            self.model = model.to(self.device).eval()
        except (RuntimeError, AssertionError) as e:  # torch raises both for a missing backend
            raise ValueError(f"device={device!r}: the model cannot be moved there ({e}); use "
                             "device='cpu'") from e

    # -------------------------------------------------------------------- loading
    @classmethod
    def load(cls, model_dir, device="cpu") -> FCNPredictor:
        """Load a model folder written by :func:`fcn_gnn.model_folder.save_model` (every
        checksum verified: :func:`fcn_gnn.model_folder.load_model`)."""
        device = torch_device(device)
        model, spec, meta = load_model(model_dir)
        return cls(model, spec, meta=meta, model_dir=Path(model_dir), device=device)

    # -------------------------------------------------------------------- inference
    def inputs(self, positions, radii, box, shift=0.0):
        """``(x, edge_index, edge_attr)`` of a configuration, as in training."""
        return self.spec.tensors(positions, radii, box, shift)

    def logits(self, positions, radii, box, shift=0.0, symmetrize: bool = False) -> np.ndarray:
        """(N,) float logits of one configuration.

        ``symmetrize=True`` averages them with the logits of the half-turned configuration
        (:func:`fcn_env.geometry.half_turn`, particle by particle): simple shear is invariant
        under the half-turn, so the true labels are too, but the model is not (its edge
        features carry the signed separation).  Costs two evaluations; on the noise study's
        test graphs it adds 0.000-0.012 MCC (results/noise/half_turn.md)."""
        lg = self._logits(positions, radii, box, shift)
        if symmetrize:
            lg = 0.5 * (lg + self._logits(half_turn(positions, box, shift), radii, box, shift))
        return lg

    def _logits(self, positions, radii, box, shift) -> np.ndarray:
        x, ei, ea = self.inputs(positions, radii, box, shift)
        with torch.inference_mode():
            out = self.model(x.to(self.device), ei.to(self.device), ea.to(self.device))
        return self._finite(out.double().cpu().numpy(), "this configuration")

    def _finite(self, logits: np.ndarray, what: str) -> np.ndarray:
        """``logits`` if all are finite; else ModelFolderError (no labels from NaN)."""
        bad = int(np.sum(~np.isfinite(logits)))
        if bad:
            where = self.model_dir if self.model_dir is not None else "the model"
            raise ModelFolderError(
                f"{where}: the weights give {bad} non-finite logit(s) (NaN/inf) of {logits.size} "
                f"for {what}: the weights are damaged or their training diverged; no labels "
                "or probabilities are returned")
        return logits

    def predict_proba(self, positions, radii, box, shift=0.0,
                      symmetrize: bool = False) -> np.ndarray:
        """(N,) float64 probability that each particle has a frictional contact."""
        return 1.0 / (1.0 + np.exp(-self.logits(positions, radii, box, shift, symmetrize)))

    def predict(self, positions, radii, box, shift=0.0, symmetrize: bool = False) -> np.ndarray:
        """(N,) bool node labels (probability > 0.5)."""
        return self.logits(positions, radii, box, shift, symmetrize) > 0.0

    def logits_graphs(self, graphs, batch_size: int = 8,
                      symmetrize: bool = False) -> list[np.ndarray]:
        """Logits of many graphs (``Data`` with ``x``, ``edge_index``, ``edge_attr``), one
        (N_g,) array each (:func:`fcn_gnn.inference.concat_logits`).  ``symmetrize`` as in
        :meth:`logits`: the graphs must then carry ``pos``, ``radius``, ``box`` and ``shift``
        (the dataset's do), from which the half-turned graphs are built with this model's
        graph settings."""
        graphs = list(graphs)
        out = [self._finite(lg, f"graph {k}") for k, lg in
               enumerate(concat_logits(self.model, graphs, self.device, batch_size))]
        if not symmetrize:
            return out
        turned = []
        for k, g in enumerate(graphs):
            x, ei, ea = self.inputs(*half_turned_configuration(
                g, f"logits_graphs(symmetrize=True): graph {k}"))
            turned.append(SimpleNamespace(x=x, edge_index=ei, edge_attr=ea))
        back = concat_logits(self.model, turned, self.device, batch_size)
        return [0.5 * (a + self._finite(b, f"half-turned graph {k}"))
                for k, (a, b) in enumerate(zip(out, back, strict=True))]

    def predict_graphs(self, graphs, batch_size: int = 8,
                       symmetrize: bool = False) -> list[np.ndarray]:
        """(N_g,) bool labels of many prebuilt graphs (see :meth:`logits_graphs`)."""
        return [lg > 0.0 for lg in self.logits_graphs(graphs, batch_size, symmetrize)]
