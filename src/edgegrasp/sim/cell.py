"""The simulated grasping cell in PyBullet (DIRECT, headless): torso with both arms, table, objects, a
calibration board, and the fixed RGB-D camera with its real lens (sim/camera.py).

Everything comes from one Scenario. PyBullet's conventions (quaternions xyzw, column-major matrices)
stay in frames.py and sim/camera.py.
"""

from __future__ import annotations

import functools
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
from edgegrasp.scenario import Scenario
from edgegrasp.sim.camera import (
    LensModel,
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
        cv2.imwrite(
            str(tex_path), cv2.cvtColor(board_texture(self.board_spec, scenario.board_margin_m), cv2.COLOR_RGB2BGR)
        )
        _write_board_mesh(tmp / "board.obj", extent)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(tmp / "board.obj"), physicsClientId=c)
        self.board = pb.createMultiBody(0, -1, vis, basePosition=[0, 0, -10], physicsClientId=c)
        pb.changeVisualShape(
            self.board,
            -1,
            textureUniqueId=pb.loadTexture(str(tex_path), physicsClientId=c),
            rgbaColor=[1, 1, 1, 1],
            physicsClientId=c,
        )
        cam = scenario.camera
        self._view = gl_view_matrix(cam.X_WC)
        self._proj_pinhole = gl_projection_matrix(cam.K, cam.size_px, cam.near_m, cam.far_m)

    @functools.cached_property
    def lens(self) -> LensModel:
        """The camera's lens model (distortion maps, ~60 ms to build): made on the first render, so a
        world used only for collision checks never pays for it."""
        cam = self.scenario.camera
        return lens_model(cam.K, np.array(cam.dist), cam.size_px, cam.supersample)

    @functools.cached_property
    def _proj(self) -> list[float]:
        cam = self.scenario.camera
        return gl_projection_matrix(self.lens.K_render, self.lens.size_render_px, cam.near_m, cam.far_m)  # type: ignore[no-any-return]

    def pinhole_segmentation(self) -> np.ndarray:
        """Fast (H, W) body-id image through the ideal pinhole K (no lens, no supersampling): for
        visibility checks before the full render."""
        w, h = self.scenario.camera.size_px
        *_, seg = pb.getCameraImage(
            w, h, self._view, self._proj_pinhole, renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client
        )
        return np.reshape(np.asarray(seg), (h, w))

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

    def object_pose_W(self, o) -> np.ndarray:  # type: ignore[no-untyped-def]
        """X_WO of an ObjectSpec resting on the table (O at the object's centre)."""
        z = self.scenario.table.top_z_B_m + o.size_m[2] / 2
        return self.X_WB @ make_X(rot_z(o.yaw_rad), np.array([o.xy_B_m[0], o.xy_B_m[1], z]))

    def add_object(self, o) -> int:  # type: ignore[no-untyped-def]
        """Add an ObjectSpec resting on the table (0.1 kg)."""
        c = self.client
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

    def set_lighting(self, lighting) -> None:  # type: ignore[no-untyped-def]
        """Change the lights (robustness sweeps); the camera and the world stay."""
        self.scenario = replace(self.scenario, lighting=lighting)

    def set_arm(self, side: str, q_rad: np.ndarray) -> None:
        spec = default_arm(side)
        for name, a in zip(spec.joint_names, q_rad, strict=True):
            pb.resetJointState(self.robot, self.joint_index[f"{side}_{name}"], float(a), physicsClientId=self.client)

    def object_poses_W(self) -> dict[str, np.ndarray]:
        """{object name: X_WO (4, 4)} as the simulation holds them now (after settling: the truth)."""
        c = self.client
        return {
            n: X_from_pybullet(*pb.getBasePositionAndOrientation(b, physicsClientId=c)) for n, b in self.objects.items()
        }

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
        X = X_WK if X_WK is not None else make_X(np.eye(3), np.array([0.0, 0.0, -10.0]))
        pos, quat = X_to_pybullet(X)
        pb.resetBasePositionAndOrientation(self.board, pos, quat, physicsClientId=self.client)

    def render(self) -> Frame:
        """The camera's frame (distorted, antialiased), without noise."""
        cam, light = self.scenario.camera, self.scenario.lighting
        w, h = self.lens.size_render_px
        _, _, rgba, zbuf, seg = pb.getCameraImage(
            w, h, self._view, self._proj, lightDirection=list(light.direction_W), lightColor=list(light.colour),
            lightDistance=3.0, shadow=int(light.shadows), lightAmbientCoeff=light.ambient,
            lightDiffuseCoeff=light.diffuse, lightSpecularCoeff=light.specular, renderer=pb.ER_TINY_RENDERER,
            physicsClientId=self.client,
        )  # fmt: skip
        rgb = np.reshape(np.asarray(rgba, np.uint8), (h, w, 4))[..., :3]
        if light.intensity != 1.0:
            rgb = np.clip(rgb.astype(np.float32) * light.intensity, 0, 255).astype(np.uint8)
        depth = depth_from_zbuffer(np.reshape(zbuf, (h, w)), cam.near_m, cam.far_m)
        rgb_d, depth_d, seg_d = distort(self.lens, rgb, depth, np.reshape(np.asarray(seg), (h, w)))
        return Frame(rgb_d, depth_d, seg_d)

    @property
    def X_CW(self) -> np.ndarray:
        return inv_X(self.scenario.camera.X_WC)


def add_noise(frame: Frame, scenario: Scenario, rng: np.random.Generator) -> Frame:
    """Sensor noise: Gaussian colour noise, depth noise with std a + b z^2 (structured-light-like)."""
    cam = scenario.camera
    rgb = np.clip(frame.rgb.astype(np.float32) + rng.normal(0, cam.colour_noise_std, frame.rgb.shape), 0, 255).astype(
        np.uint8
    )
    a, b = cam.depth_noise_m
    d = frame.depth_m + rng.normal(0, 1, frame.depth_m.shape).astype(np.float32) * (a + b * frame.depth_m**2)
    return Frame(rgb, d.astype(np.float32), frame.seg)
