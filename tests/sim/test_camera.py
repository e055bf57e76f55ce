"""The K <-> OpenGL conversion measured on PyBullet renders, the lens remap, depth, the board texture."""

import numpy as np
import pybullet as pb
import pytest

from edgegrasp.frames import R_to_quat_xyzw, rot_x, rot_y
from edgegrasp.scenario import look_at
from edgegrasp.sim.camera import depth_from_zbuffer, gl_projection_matrix, gl_view_matrix, lens_model, project

W, H = 640, 480
K = np.array([[600.0, 0, 322.5], [0, 600.0, 236.0], [0, 0, 1]])
NEAR, FAR = 0.05, 4.0


def _rendered_ray_shift_px(K: np.ndarray, sample_offset_px=None) -> np.ndarray:
    """Render two tilted planes through the origin and fit the pixel shift (du, dv) that best explains
    the rendered depth against rays through the pixel centres under K (each plane constrains one
    direction)."""
    X_WC = look_at(np.array([0.3, -0.2, 1.0]), np.array([0.0, 0.0, 0.0]))
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    R_WC, o = X_WC[:3, :3], X_WC[:3, 3]
    A, b = [], []
    for R in (rot_x(np.radians(35)), rot_y(np.radians(35))):
        c = pb.connect(pb.DIRECT)
        n = R @ np.array([0.0, 0.0, 1.0])
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[1, 1, 0.005], physicsClientId=c)
        pb.createMultiBody(0, -1, vis, (-n * 0.005).tolist(), R_to_quat_xyzw(R).tolist(), physicsClientId=c)
        P = gl_projection_matrix(K, (W, H), NEAR, FAR, *(() if sample_offset_px is None else (sample_offset_px,)))
        img = pb.getCameraImage(W, H, gl_view_matrix(X_WC), P,
                                renderer=pb.ER_TINY_RENDERER, physicsClientId=c)  # fmt: skip
        pb.disconnect(c)
        d = depth_from_zbuffer(np.reshape(img[3], (H, W)), NEAR, FAR).astype(float)

        def plane_depth(du: float, dv: float, n: np.ndarray = n) -> np.ndarray:
            rays = np.stack([(u + du - K[0, 2]) / K[0, 0], (v + dv - K[1, 2]) / K[1, 1], np.ones((H, W))], -1)
            return ((-o) @ n) / ((rays @ R_WC.T) @ n)  # z_C of the ray's hit (rays have z_C = 1)

        m0 = plane_depth(0, 0)
        ok = (d < FAR * 0.99) & (m0 > 0)
        A.append(np.stack([(plane_depth(0.1, 0) - m0)[ok] / 0.1, (plane_depth(0, 0.1) - m0)[ok] / 0.1], 1))
        b.append((d - m0)[ok])
    sol, *_ = np.linalg.lstsq(np.concatenate(A), np.concatenate(b), rcond=None)
    return sol


def test_rendered_pixel_centres_follow_K():
    """Known 3D points (two planes) land where K puts them: < 0.05 px."""
    shift = _rendered_ray_shift_px(K)
    assert np.all(np.abs(shift) < 0.05), shift


def test_projection_without_the_renderer_offset_is_half_a_pixel_off():
    """The measured TinyRenderer convention is real: a centre-exact matrix is off by (-0.5, +0.5) px."""
    shift = _rendered_ray_shift_px(K, sample_offset_px=(0.0, 0.0))
    assert np.allclose(shift, (-0.5, 0.5), atol=0.05), shift


def test_depth_from_zbuffer_endpoints():
    z = depth_from_zbuffer(np.array([0.0, 1.0]), NEAR, FAR)
    assert np.allclose(z, (NEAR, FAR), rtol=1e-6)


def test_lens_maps_invert_the_distortion():
    dist = np.array([-0.12, 0.06, 0.0008, -0.0006, -0.01])
    lens = lens_model(K, dist, (W, H), supersample=3)
    assert lens.margin_px > 0 and lens.size_render_px == ((W + 2 * lens.margin_px) * 3, (H + 2 * lens.margin_px) * 3)
    # an ideal (undistorted) pixel, distorted by the lens, lands back on the output pixel
    v, u = np.meshgrid(np.arange(0, H, 37), np.arange(0, W, 41), indexing="ij")
    ideal = np.stack([lens.map_x[v, u] - lens.margin_px, lens.map_y[v, u] - lens.margin_px], -1).reshape(-1, 2)
    rays = np.c_[(ideal - K[:2, 2]) / np.diag(K)[:2], np.ones(len(ideal))]
    back = project(K, dist, np.eye(4), rays)
    assert np.abs(back - np.stack([u.ravel(), v.ravel()], 1)).max() < 1e-3


@pytest.mark.parametrize("spec", ["chessboard:9x6:0.03", "charuco:6x5:0.04:0.03:DICT_5X5_100"])
def test_rendered_board_corners_match_their_projection(spec):
    """The textured board seen through the lens: detected corners within 0.35 px of the truth."""
    from dataclasses import replace

    from edgegrasp.camera.board import detect
    from edgegrasp.frames import make_X
    from edgegrasp.scenario import Scenario
    from edgegrasp.sim.cell import Cell

    sc = replace(Scenario(seed=0), board=spec)
    with Cell(sc) as cell:
        X_WC = sc.camera.X_WC
        b = cell.board_spec
        ctr = b.object_points().mean(axis=0)
        R = X_WC[:3, :3] @ rot_y(np.radians(25)) @ rot_x(np.radians(-15))
        X_WK = make_X(R, X_WC[:3, 3] + X_WC[:3, :3] @ np.array([0.03, 0.02, 0.55]) - R @ ctr)
        cell.set_board(X_WK)
        frame = cell.render()
        det = detect(frame.rgb, b)
        assert det is not None
        truth = project(
            sc.camera.K, np.array(sc.camera.dist), cell.X_CW, (R @ b.object_points()[det.ids].T).T + X_WK[:3, 3]
        )
        err = np.linalg.norm(det.corners_px - truth, axis=1)
        assert np.median(err) < 0.15 and err.max() < 0.35, (np.median(err), err.max())
        assert (frame.seg == cell.board).sum() > 10_000  # segmentation knows the board


def test_visible_fraction_is_one_alone_small_behind_a_taller_box_and_zero_out_of_view():
    """Cell.visible_fractions (the benchmark's visib_fract): a cube seen alone, the same cube with a
    tall box between it and the camera, and one placed outside the image."""
    import dataclasses

    from edgegrasp.scenario import ObjectSpec, Scenario
    from edgegrasp.sim.cell import Cell, object_pose_W

    base = Scenario().validate()
    xy = np.array([0.25, -0.10])
    to_camera = base.X_BC[:2, 3] - xy
    wall_xy = xy + 0.05 * to_camera / np.linalg.norm(to_camera)
    cube = ObjectSpec("cube", "box", (0.03, 0.03, 0.03), (0.8, 0.2, 0.2, 1.0), tuple(xy), 0.0)
    wall = ObjectSpec("wall", "box", (0.04, 0.12, 0.20), (0.2, 0.2, 0.8, 1.0), tuple(wall_xy),
                      float(np.arctan2(to_camera[1], to_camera[0])))  # fmt: skip
    far = ObjectSpec("far", "box", (0.03, 0.03, 0.03), (0.2, 0.8, 0.2, 1.0), (0.25, 1.5), 0.0)
    with Cell(dataclasses.replace(base, objects=(cube, far))) as cell:
        alone = cell.visible_fractions()
        cell.set_objects((cube, wall))
        hidden = cell.visible_fractions()
        poses = cell.object_poses_W()
    assert alone["cube"] > 0.99 and alone["far"] == 0.0, alone
    assert hidden["cube"] < 0.3 and hidden["wall"] > 0.99, hidden
    assert np.allclose(poses["cube"][:3, 3], object_pose_W(base, cube)[:3, 3], atol=1e-6)  # put back
