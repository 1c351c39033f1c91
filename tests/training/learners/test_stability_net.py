"""The learned stability scores' labels and input planes (training/learners/stability_net.py): the labels
are WallE's S of the container's own top view whatever the container's index, in float32, and the
planes carry what S depends on (the cell's coordinates through the i + j term)."""

from __future__ import annotations

import numpy as np

from service.engine import Box, ContainerSpec, Placement, ShipmentState
from training.anchors import score_maps
from training.learners import stability_net

BIN = ContainerSpec(10, 10, 10)


def test_labels_are_the_top_views_scores_whatever_the_containers_index() -> None:
    # container 1 holds what container 0 of `alone` holds: the labels must not tell them apart
    state = ShipmentState(BIN, 2)
    state.place(Placement(0, 0, 0, 0, 10, 10, 3, "lwh"))
    state.place(Placement(1, 0, 0, 0, 4, 4, 4, "lwh"))
    alone = ShipmentState(BIN, 1)
    alone.place(Placement(0, 0, 0, 0, 4, 4, 4, "lwh"))
    box = Box(3, 2, 5)
    labels = stability_net.labels_of(state, 1, box)
    expected = score_maps(alone, 0, box).scores
    assert labels.dtype == np.float32
    np.testing.assert_array_equal(np.isfinite(labels), np.isfinite(expected))
    np.testing.assert_allclose(labels[np.isfinite(labels)], expected[np.isfinite(expected)], rtol=1e-6)
    # the served ranking (score_maps of container 1) differs by a constant only: the same order
    served = score_maps(state, 1, box).scores
    f = np.isfinite(served)
    offset = served[f] - labels[f]
    assert offset.max() < 0 and np.ptp(offset) < 1e-5
    assert stability_net.walle_top(served, 10).tolist() == stability_net.walle_top(labels, 10).tolist()


def test_planes_carry_the_cells_coordinates_and_the_footprint_at_the_origin() -> None:
    heights = np.zeros((8, 6), dtype=np.int32)
    ext = np.array([[3, 2, 5], [2, 3, 5]])
    x = stability_net.planes(heights, 10, ext)
    assert x.shape == (2, stability_net.N_PLANES, 8, 6)
    assert x[0, 1].sum() == 6 and x[0, 1, :3, :2].all()
    np.testing.assert_allclose(x[1, 5], np.arange(8)[:, None].repeat(6, 1) / 8)
    np.testing.assert_allclose(x[1, 6], np.arange(6)[None, :].repeat(8, 0) / 6)
