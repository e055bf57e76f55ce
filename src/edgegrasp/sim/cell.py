"""The simulated grasping cell in PyBullet (DIRECT, headless): torso with both arms, table, objects, a
calibration board, and the fixed RGB-D camera with its real lens (sim/camera.py).

Everything comes from one Scenario. PyBullet's conventions (quaternions xyzw, column-major matrices)
stay in frames.py and sim/camera.py.

Rendering (camera.renderer). "supersampled": TinyRenderer draws the whole canvas s x s per pixel (9x the
pixels at s = 3). "composite" (default, ~1/4 of the cost): TinyRenderer draws the canvas once at 1x (depth
and segmentation are the same pixel-centre samples either way), then
- windows around each object are drawn s x s without shadows and box-filtered into it (their edges
  antialiased), times the canvas's shadow at each pixel centre;
- the board is drawn plain white, so its canvas pixels hold the shading g (TinyRenderer's colour is
  albedo x (ambient + shadow (diffuse + specular)) x light, clipped at 255); each board pixel's colour
  is g times the print's mean albedo over s x s sub-pixel rays intersected with the board plane: the
  print is sampled exactly (a chessboard's squares analytically), not through a texture lookup.
"""

from __future__ import annotations

import functools
import math
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pybullet as pb

from edgegrasp.arm.spec import default_arm
from edgegrasp.arm.urdf import torso_urdf, write_urdf
from edgegrasp.camera.board import BoardSpec
from edgegrasp.frames import X_from_pybullet, X_to_pybullet, inv_X, make_X, rot_z
from edgegrasp.meshes import resolve_urdf
from edgegrasp.planning.world import TRAY_WALL_M, tray_parts
from edgegrasp.scenario import ObjectSpec, Scenario
from edgegrasp.sim.camera import (
    LensModel,
    box_filter,
    canvas_from_supersampled,
    crop_K,
    depth_from_zbuffer,
    distort,
    gl_projection_matrix,
    gl_view_matrix,
    lens_model,
)

TEXTURE_PX_PER_SQUARE = 60


@dataclass(frozen=True)
class Frame:
    """One camera frame: colour (H, W, 3) uint8 RGB, depth (H, W) float32 metres along z_C,
    segmentation (H, W) int32 (PyBullet body id, -1 background). No sensor noise yet."""

    rgb: np.ndarray
    depth_m: np.ndarray
    seg: np.ndarray
    # per pixel, for the active-stereo sensor (sim/sensor.py): (H, W) float32 albedo and gloss in [0, 1]
    albedo: np.ndarray | None = None
    gloss: np.ndarray | None = None


def board_extent_m(board: BoardSpec, margin_m: float) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of the printed board in its frame K."""
    s = board.square_m
    if board.kind == "chessboard":
        return (-s - margin_m, board.cols * s + margin_m, -s - margin_m, board.rows * s + margin_m)
    return (-margin_m, board.cols * s + margin_m, -margin_m, board.rows * s + margin_m)


def board_texture(board: BoardSpec, margin_m: float) -> np.ndarray:
    """The printed pattern as an RGB image; pixel (row, col) <-> (y_K, x_K) linearly over the extent."""
    ppm = TEXTURE_PX_PER_SQUARE / board.square_m
    x0, x1, y0, y1 = board_extent_m(board, margin_m)
    w, h = round((x1 - x0) * ppm), round((y1 - y0) * ppm)
    if board.kind == "charuco":
        img = board.charuco_board().generateImage(
            (round(board.cols * board.square_m * ppm), round(board.rows * board.square_m * ppm))
        )
        out = np.full((h, w), 255, np.uint8)
        m = round(margin_m * ppm)
        out[m : m + img.shape[0], m : m + img.shape[1]] = img
        return cv2.cvtColor(out, cv2.COLOR_GRAY2RGB)
    xs = x0 + (np.arange(w) + 0.5) / ppm
    ys = y0 + (np.arange(h) + 0.5) / ppm
    X, Y = np.meshgrid(xs, ys)
    ix, iy = np.floor(X / board.square_m + 1), np.floor(Y / board.square_m + 1)  # square indices from the edge
    inside = (
        (X >= -board.square_m)
        & (X < board.cols * board.square_m)
        & (Y >= -board.square_m)
        & (Y < board.rows * board.square_m)
    )
    black = inside & ((ix + iy) % 2 == 0)
    img = np.where(black, 0, 255).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB)


def board_albedo(board: BoardSpec, margin_m: float, x_K_m: np.ndarray, y_K_m: np.ndarray,
                 texture: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
    """The print's reflectance in [0, 1] at board-plane points (x_K, y_K) (m, any shape, same shape out):
    a chessboard's squares exactly; a ChArUco board by bilinear lookup in ``texture`` (board_texture's
    image, made when None); white beyond the print (the board's margin)."""
    x0, _, y0, _ = board_extent_m(board, margin_m)
    if board.kind == "chessboard":
        sq = board.square_m
        ix, iy = np.floor(x_K_m / sq + 1), np.floor(y_K_m / sq + 1)
        inside = (x_K_m >= -sq) & (x_K_m < board.cols * sq) & (y_K_m >= -sq) & (y_K_m < board.rows * sq)
        return np.where(inside & ((ix + iy) % 2 == 0), 0.0, 1.0)
    tex = (texture if texture is not None else board_texture(board, margin_m))[..., 0].astype(np.float32) / 255
    ppm = TEXTURE_PX_PER_SQUARE / board.square_m
    col = np.clip((x_K_m - x0) * ppm - 0.5, 0, tex.shape[1] - 1.001)
    row = np.clip((y_K_m - y0) * ppm - 0.5, 0, tex.shape[0] - 1.001)
    c0, r0 = np.floor(col).astype(int), np.floor(row).astype(int)
    fc, fr = col - c0, row - r0
    top = tex[r0, c0] * (1 - fc) + tex[r0, c0 + 1] * fc
    bottom = tex[r0 + 1, c0] * (1 - fc) + tex[r0 + 1, c0 + 1] * fc
    return top * (1 - fr) + bottom * fr


def _write_board_mesh(path: Path, extent: tuple[float, float, float, float]) -> None:
    """A quad in the board's z = 0 plane, facing -z_K (towards a camera that sees the board's front),
    texture v running with y_K (rows top-down)."""
    x0, x1, y0, y1 = extent
    text = (
        f"v {x0} {y0} 0\nv {x1} {y0} 0\nv {x1} {y1} 0\nv {x0} {y1} 0\n"
        "vt 0 1\nvt 1 1\nvt 1 0\nvt 0 0\n"
        "vn 0 0 -1\n"
        "f 1/1/1 3/3/1 2/2/1\nf 1/1/1 4/4/1 3/3/1\n"
    )
    path.write_text(text)


def object_pose_W(scenario: Scenario, o: ObjectSpec) -> np.ndarray:
    """X_WO (4, 4) of an ObjectSpec of the scenario, resting on its table (O at the object's centre)."""
    z = scenario.table.top_z_B_m + o.size_m[2] / 2
    return scenario.X_WB @ make_X(rot_z(o.yaw_rad), np.array([o.xy_B_m[0], o.xy_B_m[1], z]))


class Cell:
    """A PyBullet world built from a Scenario. Use as a context manager (disconnects on exit)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.client = pb.connect(pb.DIRECT)
        self._tmp = tempfile.TemporaryDirectory(prefix="edgegrasp-cell-")
        tmp = Path(self._tmp.name)
        c = self.client
        pos, quat = X_to_pybullet(scenario.X_WT)
        self.robot = pb.loadURDF(
            str(write_urdf(torso_urdf(), tmp / "torso.urdf")), pos, quat, useFixedBase=True, physicsClientId=c
        )
        self.joint_index = {
            pb.getJointInfo(self.robot, j, physicsClientId=c)[1].decode(): j
            for j in range(pb.getNumJoints(self.robot, physicsClientId=c))
        }
        self.X_WB = scenario.X_WB
        t = scenario.table
        X_W_box = self.X_WB @ make_X(np.eye(3), np.array(t.box_centre_B_m))
        self.table = self._box(X_W_box, [v / 2 for v in t.box_size_m], t.rgba)
        self.objects: dict[str, int] = {}
        for o in scenario.objects:
            self.add_object(o)
        self.board_spec = BoardSpec.parse(scenario.board)
        extent = board_extent_m(self.board_spec, scenario.board_margin_m)
        tex_path = tmp / "board.png"
        self._board_texture = board_texture(self.board_spec, scenario.board_margin_m)
        cv2.imwrite(str(tex_path), cv2.cvtColor(self._board_texture, cv2.COLOR_RGB2BGR))
        _write_board_mesh(tmp / "board.obj", extent)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(tmp / "board.obj"), physicsClientId=c)
        self.board = pb.createMultiBody(0, -1, vis, basePosition=[0, 0, -10], physicsClientId=c)
        self.X_WK: np.ndarray | None = None
        cam = scenario.camera
        # composite: the board stays plain white (its print is computed exactly at render time)
        texture = pb.loadTexture(str(tex_path), physicsClientId=c) if cam.renderer == "supersampled" else -1
        pb.changeVisualShape(self.board, -1, textureUniqueId=texture, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
        self._view = gl_view_matrix(cam.X_WC)
        self._shadowless_draws = 0  # TinyRenderer draws without shadows in this client (_draw)

    @functools.cached_property
    def lens(self) -> LensModel:
        """The camera's lens model (distortion maps, ~60 ms to build): made on the first render, so a
        world used only for collision checks never pays for it."""
        cam = self.scenario.camera
        return lens_model(cam.K, np.array(cam.dist), cam.size_px, cam.supersample)

    def _draw(self, size_px: tuple[int, int], K: np.ndarray, lit: bool = True,
              shadows: bool = True) -> tuple[np.ndarray, ...]:  # fmt: skip
        """TinyRenderer's (rgb uint8 (h, w, 3), depth m (h, w), segmentation (h, w)) through pinhole K
        (OpenCV pixels, module doc of sim/camera.py), with the scenario's lights (lit) or without, its
        shadows or none (TinyRenderer's shadow map has the image's resolution: a small window's is
        too coarse to use). Measured (pybullet 3.2.7): every draw without shadows, lit or not, toggles
        a state of the client that changes the shaded colour of a few pixels by 1 in the draws after
        it; render() evens the count before each frame, so a frame depends on its view alone, not on
        how many windows the process drew before (parallel captures: sim/views.py)."""
        cam, light = self.scenario.camera, self.scenario.lighting
        w, h = size_px
        lights = dict(
            lightDirection=list(light.direction_W), lightColor=list(light.colour), lightDistance=3.0,
            shadow=int(light.shadows and shadows), lightAmbientCoeff=light.ambient, lightDiffuseCoeff=light.diffuse,
            lightSpecularCoeff=light.specular,
        ) if lit else {}  # fmt: skip
        proj = gl_projection_matrix(K, size_px, cam.near_m, cam.far_m)
        _, _, rgba, zbuf, seg = pb.getCameraImage(
            w, h, self._view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client, **lights
        )
        if not lights.get("shadow"):
            self._shadowless_draws += 1
        rgb = np.reshape(np.asarray(rgba, np.uint8), (h, w, 4))[..., :3]
        depth = depth_from_zbuffer(np.reshape(zbuf, (h, w)), cam.near_m, cam.far_m)
        return rgb, depth, np.reshape(np.asarray(seg), (h, w))

    def pinhole_segmentation(self, window: tuple[int, int, int, int] | None = None) -> np.ndarray:
        """Fast (H, W) body-id image through the ideal pinhole K (no lens, no supersampling, no lights): for
        visibility checks before the full render. window (u0, v0, w, h) px: only that part of the image
        (the same pixels as the whole image's), at a fraction of the cost."""
        cam = self.scenario.camera
        u0, v0, w, h = window if window is not None else (0, 0, *cam.size_px)
        return self._draw((w, h), crop_K(cam.K, u0, v0), lit=False)[2]

    def _object_windows(self, seg: np.ndarray, pad_px: int = 2) -> list[tuple[int, int, int, int]]:
        """(u0, v0, w, h) canvas windows around each object's pixels (padded), clipped to the canvas."""
        H, W = seg.shape
        out = []
        for body in self.objects.values():
            vs, us = np.nonzero(seg == body)
            if len(us):
                u0, v0 = max(int(us.min()) - pad_px, 0), max(int(vs.min()) - pad_px, 0)
                u1, v1 = min(int(us.max()) + pad_px + 1, W), min(int(vs.max()) + pad_px + 1, H)
                out.append((u0, v0, u1 - u0, v1 - v0))
        return out

    def _board_rays_K(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where canvas rays through pixel positions (u, v) (any shape) meet the board plane z_K = 0:
        (x_K, y_K) in metres."""
        K = self.lens.K_canvas
        X_KC = inv_X(self.X_WK) @ self.scenario.camera.X_WC  # type: ignore[arg-type]
        R, t = X_KC[:3, :3], X_KC[:3, 3]  # a ray d = (x, y, 1) in C is t + lam R d in K
        x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
        lam = -t[2] / (R[2, 0] * x + R[2, 1] * y + R[2, 2])
        return t[0] + lam * (R[0, 0] * x + R[0, 1] * y + R[0, 2]), t[1] + lam * (R[1, 0] * x + R[1, 1] * y + R[1, 2])

    def _board_albedo(self, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(mask (H, W) bool, albedo (n,) in [0, 1]): the canvas pixels showing the board and the print's
        mean reflectance over s x s sub-pixel rays per pixel. Pixels whose 3 x 3 neighbourhood has one
        albedo at its centres are uniform and take their centre's (the print's features span pixels)."""
        mask = seg == self.board
        if self.X_WK is None or not mask.any():
            return mask, np.zeros(0)
        s, margin = self.lens.supersample, self.scenario.board_margin_m
        vs, us = np.nonzero(mask)
        image = np.zeros(mask.shape, np.float32)
        image[vs, us] = board_albedo(self.board_spec, margin, *self._board_rays_K(us, vs), self._board_texture)
        kernel = np.ones((3, 3), np.uint8)
        edge = (cv2.dilate(image, kernel) != cv2.erode(image, kernel)) & mask
        ve, ue = np.nonzero(edge)
        off = (np.arange(s) + 0.5) / s - 0.5
        ou, ov = (a.ravel() for a in np.meshgrid(off, off))
        x_K, y_K = self._board_rays_K(ue[:, None] + ou[None, :], ve[:, None] + ov[None, :])
        image[ve, ue] = board_albedo(self.board_spec, margin, x_K, y_K, self._board_texture).mean(axis=1)
        return mask, image[vs, us]

    def _render_composite(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The 1x canvas (module doc): rgb, depth, segmentation."""
        L, s = self.lens, self.lens.supersample
        rgb, depth, seg = self._draw(L.size_canvas_px, L.K_canvas)
        rgb = rgb.copy()
        c = s // 2
        for u0, v0, w, h in self._object_windows(seg):
            rgb_s = self._draw((w * s, h * s), crop_K(L.K_render, u0 * s, v0 * s), shadows=False)[0]
            # the canvas's shadows, carried over as the ratio of the canvas pixel to the same ray
            # without shadow (the window's centre sample of that pixel): exact where a pixel is lit
            # or shadowed throughout
            patch = rgb[v0 : v0 + h, u0 : u0 + w].astype(np.float32)
            centre = rgb_s[c::s, c::s].astype(np.float32)
            shade = np.divide(patch, centre, out=np.ones_like(patch), where=centre > 0)
            filtered = box_filter(s, rgb_s).astype(np.float32) * shade
            rgb[v0 : v0 + h, u0 : u0 + w] = np.clip(np.round(filtered), 0, 255).astype(np.uint8)
        mask, albedo = self._board_albedo(seg)
        if len(albedo):
            rgb[mask] = np.round(rgb[mask].astype(np.float32) * albedo[:, None].astype(np.float32)).astype(np.uint8)
        return rgb, depth, seg

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None:
            pb.disconnect(self.client)
            self.client = None  # type: ignore[assignment]
            self._tmp.cleanup()

    def _box(self, X_W: np.ndarray, half: list[float], rgba: tuple[float, ...]) -> int:
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba), physicsClientId=c)
        pos, quat = X_to_pybullet(X_W)
        return pb.createMultiBody(0.0, col, vis, pos, quat, physicsClientId=c)

    def object_pose_W(self, o: ObjectSpec) -> np.ndarray:
        """X_WO of an ObjectSpec resting on the table (O at the object's centre)."""
        return object_pose_W(self.scenario, o)

    def add_object(self, o) -> int:  # type: ignore[no-untyped-def]
        """Add an ObjectSpec resting on the table (0.1 kg; a URDF object: its file's mass, PyBullet's
        inertia from its collision geometry, its colour and gloss the scenario's)."""
        c = self.client
        if o.kind == "urdf":
            X_WL = self.object_pose_W(o) @ o.geometry().X_OL
            body = pb.loadURDF(str(resolve_urdf(o.urdf)), globalScaling=o.scale, physicsClientId=c)
            pos, quat = X_to_pybullet(X_WL @ self._X_LI(body))
            pb.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=c)
            pb.changeVisualShape(body, -1, rgbaColor=list(o.rgba), physicsClientId=c)
            self.objects[o.name] = body
            return body
        if o.kind == "box":
            half = [s / 2 for s in o.size_m]
            col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(o.rgba), physicsClientId=c)
        else:
            r, h = o.size_m[0] / 2, o.size_m[2]
            col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=r, height=h, physicsClientId=c)
            vis = pb.createVisualShape(pb.GEOM_CYLINDER, radius=r, length=h, rgbaColor=list(o.rgba), physicsClientId=c)
        pos, quat = X_to_pybullet(self.object_pose_W(o))
        body = pb.createMultiBody(0.1, col, vis, pos, quat, physicsClientId=c)
        self.objects[o.name] = body
        return body

    def set_objects(self, objects) -> None:  # type: ignore[no-untyped-def]
        """Replace every object on the table by these ObjectSpecs (one world, many scenes)."""
        for body in self.objects.values():
            pb.removeBody(body, physicsClientId=self.client)
        self.objects = {}
        self.scenario = replace(self.scenario, objects=tuple(objects))
        for o in objects:
            self.add_object(o)

    def visible_fractions(self) -> dict[str, float]:
        """{object name: the fraction of its image silhouette that the camera sees}: its pixels in the
        pinhole segmentation of the whole cell over its pixels with every other object moved away
        (BOP's visib_fract, Hodan et al. 2018), each drawn in the window of its bounding box's
        projection; 0 for an object outside the image. The robot, board and table stay, so what they
        hide counts as hidden."""
        c, cam = self.client, self.scenario.camera
        W, H = cam.size_px
        seen = self.pinhole_segmentation()
        poses = {b: pb.getBasePositionAndOrientation(b, physicsClientId=c) for b in self.objects.values()}

        def away(b: int) -> None:  # out of the camera's view, far below the floor
            pb.resetBasePositionAndOrientation(b, (0.0, 0.0, -50.0 - b), (0, 0, 0, 1), physicsClientId=c)

        out: dict[str, float] = {}
        try:
            for b in poses:
                away(b)
            for name, body in self.objects.items():
                pb.resetBasePositionAndOrientation(body, *poses[body], physicsClientId=c)
                lo, hi = (np.array(v) for v in pb.getAABB(body, physicsClientId=c))
                corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
                p_C = corners @ self.X_CW[:3, :3].T + self.X_CW[:3, 3]
                uv = p_C[:, :2] / p_C[:, 2:] * [cam.K[0, 0], cam.K[1, 1]] + [cam.K[0, 2], cam.K[1, 2]]
                u0, v0 = max(int(uv[:, 0].min()) - 2, 0), max(int(uv[:, 1].min()) - 2, 0)
                u1, v1 = min(int(uv[:, 0].max()) + 3, W), min(int(uv[:, 1].max()) + 3, H)
                alone = 0
                if u1 > u0 and v1 > v0 and np.all(p_C[:, 2] > 0):
                    alone = int(np.count_nonzero(self.pinhole_segmentation((u0, v0, u1 - u0, v1 - v0)) == body))
                out[name] = min(float(np.count_nonzero(seen == body)) / alone, 1.0) if alone else 0.0
                away(body)
        finally:
            for b, (p, q) in poses.items():
                pb.resetBasePositionAndOrientation(b, p, q, physicsClientId=c)
        return out

    def set_lighting(self, lighting) -> None:  # type: ignore[no-untyped-def]
        """Change the lights (robustness sweeps); the camera and the world stay."""
        self.scenario = replace(self.scenario, lighting=lighting)

    def set_arm(self, side: str, q_rad: np.ndarray) -> None:
        spec = default_arm(side)
        for name, a in zip(spec.joint_names, q_rad, strict=True):
            pb.resetJointState(self.robot, self.joint_index[f"{side}_{name}"], float(a), physicsClientId=self.client)

    def _X_LI(self, body: int) -> np.ndarray:
        """A URDF body's inertial frame I in its link frame L (PyBullet's base pose is I's)."""
        info = pb.getDynamicsInfo(body, -1, physicsClientId=self.client)
        return X_from_pybullet(info[3], info[4])

    def add_bin(self, centre_B_m: tuple[float, float], size_m: tuple[float, float, float],
                rgba: tuple[float, ...] = (0.30, 0.32, 0.36, 1.0), wall_m: float = TRAY_WALL_M) -> int:  # fmt: skip
        """A static open tray standing on the table, centred at (x, y) of B, outer size (lx, ly, height)
        m along B's axes: a floor and four walls (wall_m thick: planning.world.tray_parts). Its body id."""
        top = self.scenario.table.top_z_B_m
        parts = [(c, tuple(v / 2 for v in full)) for c, full in tray_parts(size_m, wall_m)]  # half extents
        c = self.client
        kw = dict(halfExtents=[list(e) for _, e in parts], collisionFramePositions=[list(p) for p, _ in parts])
        col = pb.createCollisionShapeArray(shapeTypes=[pb.GEOM_BOX] * len(parts), physicsClientId=c, **kw)
        vis = pb.createVisualShapeArray(shapeTypes=[pb.GEOM_BOX] * len(parts), rgbaColors=[list(rgba)] * len(parts),
                                        visualFramePositions=kw["collisionFramePositions"],
                                        halfExtents=kw["halfExtents"], physicsClientId=c)  # fmt: skip
        pos, quat = X_to_pybullet(self.X_WB @ make_X(np.eye(3), np.array([centre_B_m[0], centre_B_m[1], top])))
        self.bin = pb.createMultiBody(0.0, col, vis, pos, quat, physicsClientId=c)
        return self.bin

    def add_carry_object(self, name: str, obj, X_WO: np.ndarray,  # type: ignore[no-untyped-def]
                         rgba: tuple[float, ...] = (0.75, 0.55, 0.25, 1.0)) -> int:  # fmt: skip
        """A two-arm carry's object (planning.carry.CarryObject) at X_WO (its centre): a tray (floor and
        walls: planning.world.tray_parts, x across, y along; a round handle rod along x beyond each end
        wall on two brackets), a bar or a box; obj.mass_kg, PyBullet's inertia from its shape.
        Registered with the objects; its body id."""
        c = self.client
        w, span, h = obj.size_m
        along_x = list(pb.getQuaternionFromEuler([0.0, math.pi / 2, 0.0]))  # a cylinder's axis z -> x
        shapes: list[tuple[int, tuple[float, float, float], list[float], dict]] = []  # type: ignore[type-arg]
        if obj.kind == "tray":
            for p, full in tray_parts((w, span, h), obj.wall_m):
                half = [v / 2 for v in full]
                shapes.append((pb.GEOM_BOX, (p[0], p[1], p[2] - h / 2), [0, 0, 0, 1], {"halfExtents": half}))
            r, z, rod = obj.handle_d_m / 2, obj.handle_z_O_m(), w - 0.02
            for sy in (-1.0, 1.0):
                y = sy * obj.handle_y_O_m()
                shapes.append((pb.GEOM_CYLINDER, (0.0, y, z), along_x, {"radius": r, "height": rod}))
                for sx in (-1.0, 1.0):  # brackets from the end wall out to the rod's ends
                    shapes.append((pb.GEOM_BOX, (sx * (rod / 2 - 0.004), sy * (span / 2 + obj.handle_out_m / 2), z),
                                   [0, 0, 0, 1], {"halfExtents": [0.004, obj.handle_out_m / 2, r]}))  # fmt: skip
        else:
            shapes.append((pb.GEOM_BOX, (0.0, 0.0, 0.0), [0, 0, 0, 1], {"halfExtents": [w / 2, span / 2, h / 2]}))
        kw = {"shapeTypes": [k for k, _, _, _ in shapes],
              "halfExtents": [d.get("halfExtents", [0.0, 0.0, 0.0]) for *_, d in shapes],
              "radii": [d.get("radius", 0.0) for *_, d in shapes]}  # fmt: skip
        frames = {"FramePositions": [list(p) for _, p, _, _ in shapes],
                  "FrameOrientations": [q for _, _, q, _ in shapes]}  # fmt: skip
        col = pb.createCollisionShapeArray(lengths=[d.get("height", 0.0) for *_, d in shapes], physicsClientId=c,
                                           **{f"collision{k}": v for k, v in frames.items()}, **kw)  # fmt: skip
        vis = pb.createVisualShapeArray(lengths=[d.get("height", 0.0) for *_, d in shapes],
                                        rgbaColors=[list(rgba)] * len(shapes), physicsClientId=c,
                                        **{f"visual{k}": v for k, v in frames.items()}, **kw)  # fmt: skip
        pos_W, quat_W = X_to_pybullet(X_WO)
        body = pb.createMultiBody(obj.mass_kg, col, vis, pos_W, quat_W, physicsClientId=c)
        self.objects[name] = body
        return body

    def object_poses_W(self) -> dict[str, np.ndarray]:
        """{object name: X_WO (4, 4)} as the simulation holds them now (after settling: the truth)."""
        c = self.client
        specs = {o.name: o for o in self.scenario.objects}
        out = {}
        for n, b in self.objects.items():
            X_W_base = X_from_pybullet(*pb.getBasePositionAndOrientation(b, physicsClientId=c))
            o = specs.get(n)
            if o is not None and o.kind == "urdf":  # the base pose is the inertial frame's; O = L X_OL^-1
                X_W_base = X_W_base @ inv_X(self._X_LI(b)) @ inv_X(o.geometry().X_OL)
            out[n] = X_W_base
        return out

    def object_z_W_m(self, name: str) -> float:
        """The height of an object's origin in W (m): what a lift is measured by."""
        return float(pb.getBasePositionAndOrientation(self.objects[name], physicsClientId=self.client)[0][2])

    def torso_joints(self) -> dict[str, float]:
        """{joint name: position (rad or m)} of every movable joint of the torso (both arms, fingers)."""
        c, out = self.client, {}
        for name, j in self.joint_index.items():
            if pb.getJointInfo(self.robot, j, physicsClientId=c)[2] != pb.JOINT_FIXED:
                out[name] = float(pb.getJointState(self.robot, j, physicsClientId=c)[0])
        return out

    def set_torso_joints(self, joints: dict[str, float]) -> None:
        """Set the torso's joints to recorded positions (torso_joints' form), at rest."""
        for name, a in joints.items():
            pb.resetJointState(self.robot, self.joint_index[name], float(a), 0.0, physicsClientId=self.client)

    def set_board(self, X_WK: np.ndarray | None) -> None:
        """Place the board (frame K) in the world, or hide it (None)."""
        self.X_WK = None if X_WK is None else np.array(X_WK, float)
        X = X_WK if X_WK is not None else make_X(np.eye(3), np.array([0.0, 0.0, -10.0]))
        pos, quat = X_to_pybullet(X)
        pb.resetBasePositionAndOrientation(self.board, pos, quat, physicsClientId=self.client)

    def render(self) -> Frame:
        """The camera's frame (distorted, antialiased; camera.renderer, module doc), without noise."""
        cam, light = self.scenario.camera, self.scenario.lighting
        if self._shadowless_draws % 2:  # every frame starts from the state of a new client (_draw's note)
            self._draw((2, 2), np.eye(3), lit=False)
        if cam.renderer == "supersampled":
            L = self.lens
            rgb, depth, seg = canvas_from_supersampled(L, *self._draw(L.size_render_px, L.K_render))
        else:
            rgb, depth, seg = self._render_composite()
        if self.scenario.sensor.model == "active_stereo":  # the sensor applies the light level, unclipped
            rgb, depth, seg = distort(self.lens, rgb, depth, seg)
            return Frame(rgb, depth, seg, *self.materials(seg))
        if light.intensity != 1.0:
            rgb = np.clip(rgb.astype(np.float32) * light.intensity, 0, 255).astype(np.uint8)
        return Frame(*distort(self.lens, rgb, depth, seg))

    def materials(self, seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(albedo, gloss): (H, W) float32 per pixel of a segmentation, from each body's material: an
        object's colour (mean of its RGB) and gloss, the table's colour, the robot and the board 0.5,
        matte; the background 0."""
        albedo = {self.table: float(np.mean(self.scenario.table.rgba[:3])), self.robot: 0.5, self.board: 0.5}
        gloss: dict[int, float] = {}
        for o in self.scenario.objects:
            body = self.objects.get(o.name)
            if body is not None:
                albedo[body], gloss[body] = float(np.mean(o.rgba[:3])), o.gloss
        ids = range(int(seg.max(initial=0)) + 1)
        inside = np.maximum(seg, 0)

        def per_pixel(values: dict[int, float]) -> np.ndarray:
            lut = np.array([values.get(i, 0.0) for i in ids], np.float32)
            return np.where(seg >= 0, lut[inside], np.float32(0.0))

        return per_pixel(albedo), per_pixel(gloss)

    @property
    def X_CW(self) -> np.ndarray:
        return inv_X(self.scenario.camera.X_WC)


def add_noise(frame: Frame, scenario: Scenario, rng: np.random.Generator) -> Frame:
    """The sensor: scenario.sensor.model "gaussian": colour noise, depth noise with std a + b z^2;
    "active_stereo": sim/sensor.py's model (holes, flying pixels, quantisation, exposure, highlights)."""
    cam = scenario.camera
    if scenario.sensor.model == "active_stereo":
        from edgegrasp.sim.sensor import apply_sensor

        if frame.albedo is None or frame.gloss is None:
            raise ValueError("the active-stereo sensor needs the frame's materials (Cell.render makes them)")
        rgb, depth = apply_sensor(frame.rgb, frame.depth_m, frame.seg, frame.albedo, frame.gloss, scenario, rng)
        return Frame(rgb, depth, frame.seg)
    rgb = np.clip(frame.rgb.astype(np.float32) + rng.normal(0, cam.colour_noise_std, frame.rgb.shape), 0, 255).astype(
        np.uint8
    )
    a, b = cam.depth_noise_m
    d = frame.depth_m + rng.normal(0, 1, frame.depth_m.shape).astype(np.float32) * (a + b * frame.depth_m**2)
    return Frame(rgb, d.astype(np.float32), frame.seg)
