"""Drawing of configurations and frictional contact networks (matplotlib, Agg; no pyplot).

:func:`draw_fcn` draws into any matplotlib ``Axes`` (the trainer reuses it for figures);
:func:`render_rgb` returns an ``(H, W, 3) uint8`` image (the env's ``rgb_array``).

Style (after the paper's figures): disks coloured by size (small light, large darker), disks
crossing the box edge drawn with their periodic (Lees-Edwards) images, frictional contacts as
black lines between the centres.  With ``predicted`` given, misclassified particles
(``predicted != node_labels``) are filled red.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PatchCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from fcn_env.geometry import min_image_array

__all__ = ["SMALL_COLOR", "LARGE_COLOR", "WRONG_COLOR", "draw_fcn", "render_rgb"]

SMALL_COLOR = "#b9d3ea"
LARGE_COLOR = "#5b8fc7"
WRONG_COLOR = "#e0201b"
FCN_NODE_EDGE = "black"


def _images(x, y, rad, lx, ly, shift):
    """Offsets (ox, oy) of the periodic images of a disk that intersect the box."""
    out = [(0.0, 0.0)]
    for ky in (-1, 0, 1):
        if ky == -1 and y + rad < ly:
            continue
        if ky == 1 and y - rad > 0:
            continue
        for kx in (-2, -1, 0, 1, 2):
            if kx == 0 and ky == 0:
                continue
            ox = kx * lx + ky * shift
            oy = ky * ly
            # image centre (x - ox, y - oy) for the image "below/left" convention
            cx, cy = x + ox, y + oy
            if cx + rad > 0 and cx - rad < lx and cy + rad > 0 and cy - rad < ly:
                out.append((ox, oy))
    return out


def _new_axes(lx: float, ly: float):
    """A full-figure Axes on a new Agg figure 5 inches wide with the box's aspect ratio."""
    fig = Figure(figsize=(5, 5 * ly / lx), dpi=100)
    FigureCanvasAgg(fig)
    return fig.add_axes([0, 0, 1, 1])


def _particle_classes(radii, node_labels, predicted):
    """``(wrong, in_fcn, large)`` boolean arrays of the N particles: misclassified
    (``predicted != node_labels``), in the FCN (``node_labels``), the larger size."""
    n = len(radii)
    wrong = np.zeros(n, dtype=bool)
    if predicted is not None:
        if node_labels is None:
            raise ValueError("predicted labels need node_labels to mark misclassified particles")
        predicted = np.asarray(predicted).reshape(-1)
        if predicted.shape != (n,):
            raise ValueError(f"predicted must have shape ({n},), got {predicted.shape}")
        wrong = predicted.astype(bool) != np.asarray(node_labels).reshape(-1).astype(bool)
    in_fcn = (np.zeros(n, dtype=bool) if node_labels is None
              else np.asarray(node_labels).reshape(-1).astype(bool))
    large = radii > 0.5 * (radii.min() + radii.max()) if n and radii.max() > radii.min() \
        else np.zeros(n, dtype=bool)
    return wrong, in_fcn, large


def _draw_disks(ax, positions, radii, lx, ly, shift, wrong, in_fcn, large) -> None:
    """The disks and their periodic images that enter the box, coloured by size (red when
    misclassified), FCN particles outlined in black."""
    patches, faces, edgecolors, widths = [], [], [], []
    for k in range(len(radii)):
        face = WRONG_COLOR if wrong[k] else (LARGE_COLOR if large[k] else SMALL_COLOR)
        for ox, oy in _images(positions[k, 0], positions[k, 1], radii[k], lx, ly, shift):
            patches.append(Circle((positions[k, 0] + ox, positions[k, 1] + oy), radii[k]))
            faces.append(face)
            edgecolors.append(FCN_NODE_EDGE if in_fcn[k] else "#555555")
            widths.append(0.9 if in_fcn[k] else 0.3)
    ax.add_collection(PatchCollection(patches, facecolors=faces, edgecolors=edgecolors,
                                      linewidths=widths, zorder=1))


def _draw_contacts(ax, positions, lx, ly, shift, contact_pairs, edge_frictional) -> None:
    """The frictional pairs as black lines between the centres (minimum image); a pair across
    the boundary is drawn from both sides."""
    cp = np.asarray(contact_pairs, dtype=np.int64).reshape(-1, 2)
    fr = np.asarray(edge_frictional).reshape(-1).astype(bool)
    if len(fr) != len(cp):
        raise ValueError(f"edge_frictional has {len(fr)} entries for {len(cp)} contact pairs")
    cp = cp[fr]
    if not len(cp):
        return
    d = min_image_array(positions[cp[:, 1]] - positions[cp[:, 0]], (lx, ly), shift)
    p0 = positions[cp[:, 0]]
    segs = [np.stack([p0, p0 + d], axis=1)]
    p1 = positions[cp[:, 1]]
    crossing = np.any(np.abs(p0 + d - p1) > 1e-9, axis=1)
    if np.any(crossing):  # pairs across the boundary: draw the half from j's side too
        segs.append(np.stack([p1[crossing], p1[crossing] - d[crossing]], axis=1))
    ax.add_collection(LineCollection(np.concatenate(segs), colors="black", linewidths=1.4,
                                     zorder=2))


def draw_fcn(positions, radii, box, shift, contact_pairs, edge_frictional, node_labels=None,
             predicted=None, ax=None, title=None, show_box=True):
    """Draw disks and the frictional contact network into ``ax`` and return ``ax``.

    Args:
        positions: (N, 2) centres.
        radii: (N,).
        box: (Lx, Ly); shift: Lees-Edwards offset of the image above the box.
        contact_pairs: (M, 2) pairs (any pairs, e.g. the simulator's contacts or graph links).
        edge_frictional: (M,) bool/int, which of ``contact_pairs`` are frictional (drawn).
        node_labels: (N,) true labels (1 = in the FCN); FCN particles get a black outline.
        predicted: (N,) predicted labels; particles where it differs from ``node_labels``
            are filled red (needs ``node_labels``).
        ax: a matplotlib Axes; a new Agg figure is made when None.
    """
    positions = np.asarray(positions, dtype=np.float64)
    radii = np.asarray(radii, dtype=np.float64)
    lx, ly = float(box[0]), float(box[1])
    shift = float(shift)
    n = len(radii)
    if positions.shape != (n, 2):
        raise ValueError(f"positions must have shape ({n}, 2), got {positions.shape}")
    if ax is None:
        ax = _new_axes(lx, ly)
    wrong, in_fcn, large = _particle_classes(radii, node_labels, predicted)
    _draw_disks(ax, positions, radii, lx, ly, shift, wrong, in_fcn, large)
    _draw_contacts(ax, positions, lx, ly, shift, contact_pairs, edge_frictional)
    if show_box:
        ax.plot([0, lx, lx, 0, 0], [0, 0, ly, ly, 0], color="0.3", lw=0.8, zorder=3)
    ax.set_xlim(0, lx)
    ax.set_ylim(0, ly)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        ax.set_title(title)
    return ax


def render_rgb(positions, radii, box, shift, contact_pairs, edge_frictional, node_labels=None,
               predicted=None, size=480, title=None) -> np.ndarray:
    """Draw with :func:`draw_fcn` into an Agg canvas of ``size`` pixels wide; (H, W, 3) uint8."""
    lx, ly = float(box[0]), float(box[1])
    dpi = 100
    fig = Figure(figsize=(size / dpi, size / dpi * ly / lx), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, 1] if not title else [0, 0, 1, 0.93])
    draw_fcn(positions, radii, box, shift, contact_pairs, edge_frictional,
             node_labels=node_labels, predicted=predicted, ax=ax, title=title)
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img
