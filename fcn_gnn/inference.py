"""Batched inference of a graph model: graphs concatenated into one, evaluated in pieces of a
bounded number of edges (:func:`concat_logits`), and the torch device they run on.

Used by :class:`fcn_gnn.predictor.FCNPredictor` and by the trainer's evaluation
(:mod:`fcn_gnn.fit`)."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

__all__ = ["CHUNK_EDGES", "batch_chunks", "concat_graphs", "concat_logits", "torch_device"]

#: most edges :func:`concat_logits` gives the model at once (about 8 graphs of N = 400 at the
#: paper's max_gap 0.5): larger batches are cut into pieces of this size, whose (E, hidden)
#: tensors stay in cache and are reused by the allocator instead of fresh memory from the OS
#: (8192 was measured too, 2026-12-18: no difference that stood out of the run-to-run spread)
CHUNK_EDGES = 16384


def torch_device(device) -> torch.device:
    """``torch.device(device)`` if this machine has it; ValueError naming ``device`` and what
    is available otherwise (``cuda`` without CUDA, an unknown name, a GPU index too large)."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"device={device!r} is not a torch device ({e}); allowed: 'cpu', "
                         "'cuda', 'cuda:<index>', ...") from e
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={device!r}: CUDA is not available on this machine "
                             f"(torch {torch.__version__}, torch.cuda.is_available() is "
                             "False); use device 'cpu'")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device={device!r}: this machine has "
                             f"{torch.cuda.device_count()} CUDA device(s) (indices from 0)")
    return dev


def concat_graphs(graphs) -> tuple:
    """``(x, edge_index, edge_attr)`` of several graphs as one: the three tensors the model
    reads, concatenated, with each graph's ``edge_index`` offset by the nodes before it (no
    PyG collation of the other attributes).  The trainer's loop and :func:`concat_logits`
    batch with it."""
    x = torch.cat([g.x for g in graphs])
    offsets = np.concatenate([[0], np.cumsum([int(g.x.shape[0]) for g in graphs])[:-1]])
    ei = torch.cat([g.edge_index + int(o) for g, o in zip(graphs, offsets, strict=True)], 1)
    ea = torch.cat([g.edge_attr for g in graphs])
    return x, ei, ea


def batch_chunks(sizes, batch_size: int, max_edges: int = CHUNK_EDGES) -> list[tuple[int, int]]:
    """``[(start, stop), ...]``: consecutive slices of graphs with ``sizes[k]`` edges each, at
    most ``batch_size`` graphs and (unless one graph alone exceeds it) ``max_edges`` edges
    per slice, covering every graph once in order.  ValueError on a ``batch_size`` < 1."""
    if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r} is invalid: must be an integer >= 1")
    out, start, edges = [], 0, 0
    for k, n_e in enumerate(sizes):
        if k > start and (k - start >= batch_size or edges + int(n_e) > max_edges):
            out.append((start, k))
            start, edges = k, 0
        edges += int(n_e)
    if start < len(sizes):
        out.append((start, len(sizes)))
    return out


def concat_logits(model, graphs, device, batch_size: int = 8) -> list[np.ndarray]:
    """Logits of ``model`` (in eval mode) on many graphs, batched by concatenating only
    ``x``, ``edge_index`` (offset) and ``edge_attr`` (no PyG collation of other attributes),
    under ``torch.inference_mode``: one (N_g,) float64 array per graph, in order.

    A batch is evaluated in pieces of at most :data:`CHUNK_EDGES` edges
    (:func:`batch_chunks`; the result does not depend on the batching), with the model's
    :meth:`~fcn_gnn.model.DeepGCN.infer` where it has one (its ``forward`` otherwise): large
    batches used to be slower per graph on a CPU (docs/benchmarks/simulator_inference_batch.md).
    On a CPU with ``T = torch.get_num_threads() > 1``, the pieces run on ``T`` Python threads
    of one torch thread each (torch's operators release the GIL) and torch's thread count is
    restored afterwards: the pieces of an N = 400 graph are too small for torch's own
    threads to pay.  The logits are bitwise those of one thread (each piece is computed
    alone either way).  The trainer's evaluation and
    :class:`~fcn_gnn.predictor.FCNPredictor` use it."""
    graphs = list(graphs)
    run = getattr(model, "infer", model)
    device = torch.device(device)

    def piece(chunk):
        x, ei, ea = concat_graphs(chunk)
        with torch.inference_mode():
            lg = run(x.to(device), ei.to(device), ea.to(device))
        return np.split(lg.double().cpu().numpy(),
                        np.cumsum([int(g.x.shape[0]) for g in chunk])[:-1])

    chunks = [graphs[s:e] for s, e in
              batch_chunks([int(g.edge_index.shape[1]) for g in graphs], batch_size)]
    threads = torch.get_num_threads()
    if device.type != "cpu" or threads < 2 or len(chunks) < 2:
        return [lg for ch in chunks for lg in piece(ch)]
    torch.set_num_threads(1)
    try:
        with ThreadPoolExecutor(min(threads, len(chunks))) as pool:
            return [lg for part in pool.map(piece, chunks) for lg in part]
    finally:
        torch.set_num_threads(threads)
