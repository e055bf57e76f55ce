"""The footprint claim before the watershed between top faces (perception/segment.py,
_claim_under_tops) on hand-made arrays: plane points in mm on a pixel grid, heights in m."""

import numpy as np

from edgegrasp.perception.segment import _claim_under_tops


def _scene():  # type: ignore[no-untyped-def]
    """Two 11 x 11 px top faces 30 mm high (markers 1 and 2, columns 5-15 and 25-35 of rows 5-15), a side
    face below both (rows 16-20, its points under the faces' near edge), a thin wall beyond (a rim row 22
    at 80 mm, its far side rows 23-30 below 30 mm, 2.5 mm beyond the footprints), one mixed-depth pixel
    on the rim bridging them."""
    h = w = 40
    markers = np.zeros((h, w), np.int32)
    markers[5:16, 5:16], markers[5:16, 25:36] = 1, 2
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    xy = np.stack([xx, yy], axis=-1) * 0.001  # a pixel's plane point: its grid position, 1 mm a pixel
    height = np.zeros((h, w), np.float32)
    height[5:16, 5:16] = height[5:16, 25:36] = 0.03
    height[16:21] = np.linspace(0.025, 0.005, 5)[:, None]
    xy[16:21, :, 1] = 0.0155  # the side face stands under face 1's edge
    height[21] = 0.004
    height[22] = 0.08  # the rim
    height[22, 10], xy[22, 10, 1] = 0.01, 0.017  # a mixed depth on it
    height[23:31] = 0.02
    xy[23:31, :, 1] = 0.018  # the wall's far side, 2.5 mm beyond face 1's footprint
    mask_c = np.zeros((h, w), np.uint8)
    mask_c[3:32, 3:38] = 255
    return markers, mask_c, xy, height


def test_a_side_face_under_its_top_is_its_own_and_a_wall_beyond_a_rim_is_not():
    markers, mask_c, xy, height = _scene()
    out = markers.copy()
    _claim_under_tops(out, 2, mask_c, xy, height, 0.006)
    assert (out[16:21, 6:15] == 1).all() and (out[16:21, 26:35] == 2).all()  # each face's own side face
    assert (out[22] == 0).all() and (out[23:31] == 0).all()  # the rim is higher, the wall not connected
    between = out[5:16, 17:24]  # the gap between the faces: each side within reach of the nearer only
    assert (between[:, :2] == 1).all() and (between[:, -2:] == 2).all() and (between[:, 3] == 0).all()


def test_without_the_rim_the_wall_s_far_side_is_claimed():
    """The same wall reached through claimable pixels is under face 1 (the rule is the connection)."""
    markers, mask_c, xy, height = _scene()
    height[22] = 0.01
    xy[21:23, :, 1] = 0.017
    out = markers.copy()
    _claim_under_tops(out, 2, mask_c, xy, height, 0.006)
    assert (out[23:31, 6:15] == 1).all()
