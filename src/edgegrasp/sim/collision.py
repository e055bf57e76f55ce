"""The planner's CollisionWorld (edgegrasp.planning.world) on a PyBullet cell: one arm's links, fingers
included, against bodies of the world or primitives placed in it."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np
import pybullet as pb

from edgegrasp.frames import X_from_pybullet, X_to_pybullet, make_X
from edgegrasp.planning.world import Obstacle, ShapeAt, check_indices


class PyBulletCollisionWorld:
    """Clearance of one arm (every link of the side, fingers included) from the table and obstacles
    (bodies of a PyBullet world, or primitives placed in it) at given joint angles; the world's state
    is restored afterwards.

    Every primitive obstacle of a check is screened by one query against their union (a compound
    shape: each PyBullet query costs ~5 us, whatever it contains); only where the screen finds
    something are the obstacles queried one by one, to name the first."""

    def __init__(self, client: int, robot: int, joint_ids: list[int], link_ids: list[int], margin_m: float) -> None:
        self.client, self.robot, self.joints, self.margin = client, robot, joint_ids, margin_m
        self.links = set(link_ids)
        # PyBullet keeps every shape made (removeCollisionShape only warns "TODO: dealloc"): made once
        # per geometry, and the unions of the last few obstacle sets
        self._shapes: dict[tuple[str, tuple[float, ...]], int] = {}
        self._unions: dict[tuple[ShapeAt, ...], int] = {}
        self.tcp_link: int | None = None  # the link a held object is fixed to (holding)
        self.finger_joints: list[int] = []  # the gripper's two prismatic joints (fingers_open)
        self._held: tuple[int, np.ndarray, frozenset[str]] | None = None  # (body, X_GO, obstacles it may touch)
        self._still: list[int] | None = None  # the robot's joints whose links this arm does not move
        self._on_body: dict[tuple[ShapeAt, tuple[float, ...]], bool] = {}  # _reaches_body's answers

    @contextmanager
    def holding(self, kind: str, size_m: tuple[float, float, float], X_GO: np.ndarray,
                ignore: frozenset[str] = frozenset()) -> Iterator[None]:  # fmt: skip
        """Within the block, a held object (a box or cylinder of size_m at X_GO (4, 4) in the TCP frame
        G) moves with the TCP and is checked against every obstacle but those named in ``ignore`` (where
        it is put down). A temporary body with no mass, removed afterwards: no simulation step may run
        in between (planning is)."""
        if self.tcp_link is None:
            raise ValueError("this collision world has no TCP link to hold an object with")
        shape = self._query(ShapeAt(kind, size_m, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)))["collisionShapeB"]  # type: ignore[arg-type]
        body = pb.createMultiBody(0.0, shape, -1, [0.0, 0.0, -50.0], physicsClientId=self.client)
        pb.setCollisionFilterGroupMask(body, -1, 0, 0, physicsClientId=self.client)  # no contacts in a step
        self._held = (body, np.asarray(X_GO, float), ignore)
        try:
            yield
        finally:
            self._held = None
            pb.removeBody(body, physicsClientId=self.client)

    @contextmanager
    def fingers_open(self, width_m: float) -> Iterator[None]:
        """Within the block, the fingers stand width_m / 2 each from the TCP (the pre-shape the arm will
        open to before it moves); restored afterwards."""
        c = self.client
        saved = pb.getJointStates(self.robot, self.finger_joints, physicsClientId=c) if self.finger_joints else []
        for j in self.finger_joints:
            pb.resetJointState(self.robot, j, width_m / 2, 0.0, physicsClientId=c)
        try:
            yield
        finally:
            for j, st in zip(self.finger_joints, saved, strict=True):
                pb.resetJointState(self.robot, j, st[0], st[1], physicsClientId=c)

    step_rad: float = 0.03  # check the path wherever some joint has moved this much since the last check

    def _query(self, o: Obstacle) -> dict[str, Any]:
        """getClosestPoints arguments for one obstacle."""
        if isinstance(o, int):
            return {"bodyB": o}
        key = (o.kind, o.size_m)
        if key not in self._shapes:
            if o.kind == "box":
                geometry = {"shapeType": pb.GEOM_BOX, "halfExtents": [v / 2 for v in o.size_m]}
            else:
                geometry = {"shapeType": pb.GEOM_CYLINDER, "radius": o.size_m[0] / 2, "height": o.size_m[2]}
            self._shapes[key] = pb.createCollisionShape(physicsClientId=self.client, **geometry)
        return {"bodyB": -1, "collisionShapeB": self._shapes[key], "collisionShapePositionB": o.position_W_m,
                "collisionShapeOrientationB": o.quat_W_xyzw}  # fmt: skip

    def _reaches_body(self, o: ShapeAt, query: dict[str, Any]) -> bool:
        """Whether a primitive (its query) is within the margin of a robot link this arm does not move;
        remembered while those links stand still (OMPL asks at every state)."""
        c, robot = self.client, self.robot
        if self._still is None:
            self._still = [j for j in range(pb.getNumJoints(robot, physicsClientId=c)) if j not in self.links]
        pose = tuple(st[0] for st in pb.getJointStates(robot, self._still, physicsClientId=c))
        key = (o, pose)
        if key not in self._on_body:
            if len(self._on_body) >= 256:
                self._on_body.clear()
            pts = pb.getClosestPoints(robot, distance=self.margin, physicsClientId=c, **query)
            self._on_body[key] = any(pt[3] not in self.links for pt in pts)
        return self._on_body[key]

    def _union(self, shapes: tuple[ShapeAt, ...]) -> dict[str, Any]:
        """getClosestPoints arguments for the union of these primitives (one compound shape in W)."""
        if shapes not in self._unions:
            if len(self._unions) >= 8:
                self._unions.clear()
            box = [sh.kind == "box" for sh in shapes]
            self._unions[shapes] = pb.createCollisionShapeArray(
                shapeTypes=[pb.GEOM_BOX if b else pb.GEOM_CYLINDER for b in box],
                halfExtents=[[v / 2 for v in sh.size_m] if b else [0.0] * 3 for sh, b in zip(shapes, box, strict=True)],
                radii=[0.0 if b else sh.size_m[0] / 2 for sh, b in zip(shapes, box, strict=True)],
                lengths=[0.0 if b else sh.size_m[2] for sh, b in zip(shapes, box, strict=True)],
                collisionFramePositions=[list(sh.position_W_m) for sh in shapes],
                collisionFrameOrientations=[list(sh.quat_W_xyzw) for sh in shapes],
                physicsClientId=self.client,
            )
        return {"bodyB": -1, "collisionShapeB": self._unions[shapes]}

    def first_collision(self, q_path: np.ndarray, obstacles: Mapping[str, Obstacle]) -> tuple[int, str] | None:
        """(sample index, obstacle name) of the first sample closer than the margin, or None (the first
        obstacle, in the mapping's order, that is too close there)."""
        c, robot, margin, links = self.client, self.robot, self.margin, self.links
        each = [(name, self._query(o)) for name, o in obstacles.items()]
        # a primitive reaching the robot's links this arm does not move (the torso, the other arm: their
        # own boxes) is checked per moving link behind an AABB screen: in a whole-robot query the narrow
        # phase would compute those links' contacts at every sample (~80 us of a ~100 us sample)
        on_body: list[tuple[ShapeAt, dict[str, Any]]] = []
        plain: list[ShapeAt] = []
        # what is queried at every sample: the bodies one by one, the other primitives together
        screen = []
        for (_, q), o in zip(each, obstacles.values(), strict=True):
            if isinstance(o, int):
                screen.append(q)
            elif self._reaches_body(o, q):
                on_body.append((o, q))
            else:
                plain.append(o)
        shapes = tuple(plain)
        if len(shapes) > 1:
            screen.append(self._union(shapes))
        elif shapes:
            screen.append(self._query(shapes[0]))
        boxes: list[tuple[list[float], list[float], dict[str, Any]]] = []
        for o, q in on_body:
            lo_W, hi_W = _aabb_W(o, margin)
            boxes.append((lo_W.tolist(), hi_W.tolist(), q))
        moving = sorted(links)

        def near(query: dict[str, Any]) -> bool:
            pts = pb.getClosestPoints(robot, distance=margin, physicsClientId=c, **query)
            return any(pt[3] in links for pt in pts)  # pt[3]: the robot's link index

        def near_body() -> bool:
            if not boxes:
                return False
            aabbs = [pb.getAABB(robot, j, physicsClientId=c) for j in moving]
            for lo, hi, query in boxes:
                for j, (a, b) in zip(moving, aabbs, strict=True):
                    if (
                        a[0] < hi[0]
                        and a[1] < hi[1]
                        and a[2] < hi[2]
                        and b[0] > lo[0]
                        and b[1] > lo[1]
                        and b[2] > lo[2]
                    ):
                        if pb.getClosestPoints(robot, linkIndexA=j, distance=margin, physicsClientId=c, **query):
                            return True
            return False

        held = self._held
        held_each = [(n, q) for n, q in each if held is not None and n not in held[2]]

        def held_near(query: dict[str, Any]) -> bool:
            assert held is not None
            return bool(pb.getClosestPoints(held[0], distance=margin, physicsClientId=c, **query))

        def place_held() -> None:
            assert held is not None and self.tcp_link is not None
            ls = pb.getLinkState(robot, self.tcp_link, computeForwardKinematics=True, physicsClientId=c)
            pos, quat = X_to_pybullet(X_from_pybullet(ls[4], ls[5]) @ held[1])
            pb.resetBasePositionAndOrientation(held[0], pos, quat, physicsClientId=c)

        saved = pb.getJointStates(robot, self.joints, physicsClientId=c)
        try:
            for i in check_indices(q_path, self.step_rad):
                pb.resetJointStatesMultiDof(robot, self.joints, [[a] for a in q_path[i].tolist()], physicsClientId=c)
                # getClosestPoints runs its own narrow phase on the links' current placements
                if any(near(q) for q in screen) or near_body():
                    name = next((n for n, q in each if near(q)), None)
                    if name is not None:
                        return i, name
                if held_each:
                    place_held()
                    name = next((n for n, q in held_each if held_near(q)), None)
                    if name is not None:
                        return i, f"{name} (the held object)"
            return None
        finally:  # the arm's joints as they were (cheaper than saving the whole world's state)
            pb.resetJointStatesMultiDof(robot, self.joints, [[st[0]] for st in saved],
                                        targetVelocities=[[st[1]] for st in saved], physicsClientId=c)  # fmt: skip


def _aabb_W(o: ShapeAt, grow_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (3,) m: an axis-aligned box in W holding the primitive, grown by grow_m on every side."""
    R = np.array(pb.getMatrixFromQuaternion(o.quat_W_xyzw)).reshape(3, 3)
    sx, sy, sz = o.size_m
    half = np.array([sx, sy, sz]) / 2 if o.kind == "box" else np.array([sx, sx, sz]) / 2
    reach = np.abs(R) @ half + grow_m
    return np.asarray(o.position_W_m) - reach, np.asarray(o.position_W_m) + reach


def arm_collision_world(cell, side: str, margin_m: float) -> PyBulletCollisionWorld:  # type: ignore[no-untyped-def]
    """The collision world of one arm of the cell's torso (its joints, every link of the side)."""
    from edgegrasp.arm.spec import default_arm

    joints = [cell.joint_index[f"{side}_{n}"] for n in default_arm(side).joint_names]
    links = [j for n, j in cell.joint_index.items() if n.startswith(f"{side}_")]
    world = PyBulletCollisionWorld(cell.client, cell.robot, joints, links, margin_m)
    names = {pb.getJointInfo(cell.robot, j, physicsClientId=cell.client)[12].decode(): j for j in links}
    world.tcp_link = names.get(f"{side}_tcp")
    world.finger_joints = [cell.joint_index[f"{side}_finger_{f}_joint"] for f in ("left", "right")]
    return world


def body_obstacles(cell, side: str) -> dict[str, ShapeAt]:  # type: ignore[no-untyped-def]
    """The torso itself and the other arm (as it stands now: held at home while one arm works) as the
    planner's boxes in W: their axis-aligned bounding boxes from PyBullet, so the working arm (and
    what it holds) keeps clear of its own body."""
    c = cell.client

    def box(lo, hi) -> ShapeAt:  # type: ignore[no-untyped-def]
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        return ShapeAt.at("box", tuple(hi - lo), make_X(np.eye(3), (lo + hi) / 2))

    other = "left" if side == "right" else "right"
    links = [j for n, j in cell.joint_index.items() if n.startswith(f"{other}_")]
    aabbs = np.array([pb.getAABB(cell.robot, j, physicsClientId=c) for j in links])
    return {"torso": box(*pb.getAABB(cell.robot, -1, physicsClientId=c)),
            "the other arm": box(aabbs[:, 0].min(axis=0), aabbs[:, 1].max(axis=0))}  # fmt: skip


class DualCollision:
    """Both arms of the cell's torso at given joint angles, checked against the table, the torso and
    each other, and against a carried object: standing where it is (the approach: every link; the
    descent and the retreat: every link but the fingers, which reach around its handle), or held
    (the closed chain: it moves with the right hand by X_GO and must clear the table, the torso and
    every link but the hands'). The carry planner's checker (planning.carry.Checker) for one object
    body; each check restores the joints and the object's pose. Links that touch the torso at rest
    (the shoulders) are not checked against it."""

    def __init__(self, cell, body: int, margin_m: float, step_rad: float = 0.05) -> None:  # type: ignore[no-untyped-def]
        from edgegrasp.arm.spec import default_arm

        self.cell, self.body, self.margin, self.step_rad = cell, body, margin_m, step_rad
        c, r = cell.client, cell.robot
        sides, ji = ("right", "left"), cell.joint_index
        self.joints = {s: [ji[f"{s}_{n}"] for n in default_arm(s).joint_names] for s in sides}
        self.links = {s: sorted(j for n, j in ji.items() if n.startswith(f"{s}_")) for s in sides}
        self.hand = {s: {ji[f"{s}_finger_{f}_joint"] for f in ("left", "right")} for s in sides}
        names = {pb.getJointInfo(r, j, physicsClientId=c)[12].decode(): j for s in self.links for j in self.links[s]}
        self.tcp = {s: names[f"{s}_tcp"] for s in ("right", "left")}
        self.opening_m = {"open": 0.085, "closed": 0.0}
        saved = self._save()
        try:  # the shoulders: in contact with the torso whatever the joints
            touching: set[int] = set()
            for q in (np.zeros(6), np.full(6, 0.5)):
                self._set(q, q)
                for s in self.links:
                    touching |= {j for j in self.links[s] if self._near(r, j, r, -1)}
            self.on_torso = touching
        finally:
            self._restore(saved)

    def _save(self) -> tuple[list[float], tuple]:  # type: ignore[type-arg]
        c, r = self.cell.client, self.cell.robot
        js = [pb.getJointState(r, j, physicsClientId=c)[0] for s in self.links for j in self.links[s]]
        return js, pb.getBasePositionAndOrientation(self.body, physicsClientId=c)

    def _restore(self, saved: tuple[list[float], tuple]) -> None:  # type: ignore[type-arg]
        c, r = self.cell.client, self.cell.robot
        for j, a in zip([j for s in self.links for j in self.links[s]], saved[0], strict=True):
            pb.resetJointState(r, j, a, 0.0, physicsClientId=c)
        pb.resetBasePositionAndOrientation(self.body, *saved[1], physicsClientId=c)

    def _set(self, q_r: np.ndarray, q_l: np.ndarray, opening_m: float | None = None) -> None:
        c, r = self.cell.client, self.cell.robot
        for s, q in (("right", q_r), ("left", q_l)):
            for j, a in zip(self.joints[s], q, strict=True):
                pb.resetJointState(r, j, float(a), 0.0, physicsClientId=c)
            if opening_m is not None:
                for j in self.hand[s]:
                    pb.resetJointState(r, j, opening_m / 2, 0.0, physicsClientId=c)

    def _near(self, a: int, la: int, b: int, lb: int) -> bool:
        return bool(pb.getClosestPoints(a, b, self.margin, la, lb, physicsClientId=self.cell.client))

    def __call__(self, segment: str, q_r: np.ndarray, q_l: np.ndarray, X_OG_r: np.ndarray) -> str | None:
        """Why the two arms' paths q_r, q_l (n, 6) rad of one carry segment collide (the first sample
        found, every step_rad of joint motion), or None; X_OG_r: the right hand's grasp (the object held
        at X_GO = X_OG_r^-1 in the closed chain)."""
        c, r = self.cell.client, self.cell.robot
        X_GO = np.linalg.inv(X_OG_r)
        held = segment in ("lift", "move", "lower")
        opening = self.opening_m["closed" if held else "open"]
        saved = self._save()
        try:
            idx = sorted(set(check_indices(q_r, self.step_rad)) | set(check_indices(q_l, self.step_rad)))
            for k in idx:
                self._set(q_r[k], q_l[k], opening)
                if held:
                    ls = pb.getLinkState(r, self.tcp["right"], computeForwardKinematics=True, physicsClientId=c)
                    pos, quat = X_to_pybullet(X_from_pybullet(ls[4], ls[5]) @ X_GO)
                    pb.resetBasePositionAndOrientation(self.body, pos, quat, physicsClientId=c)
                why = self._sample(segment, held, k, len(q_r))
                if why is not None:
                    return f"{why} at sample {k} of {len(q_r)}"
            return None
        finally:
            self._restore(saved)

    def _sample(self, segment: str, held: bool, k: int, n: int) -> str | None:
        """One sample's verdict; exact queries only where the bounding boxes (grown by the margin) meet."""
        c, r, table, m = self.cell.client, self.cell.robot, self.cell.table, self.margin
        sides = ("right", "left")
        links = [(s, j) for s in sides for j in self.links[s]]
        box = np.array([pb.getAABB(r, j, physicsClientId=c) for _, j in links])  # (n, 2, 3)
        others = {"table": table, "torso": r, "object": self.body}
        obox = {w: np.array(pb.getAABB(b, -1, physicsClientId=c)) for w, b in others.items()}

        def meet(bb: np.ndarray) -> np.ndarray:  # (n,) bool: the links' boxes that meet bb
            return np.all((box[:, 0] <= bb[1] + m) & (bb[0] <= box[:, 1] + m), axis=1)  # type: ignore[no-any-return]

        for what, body in others.items():
            for i in np.flatnonzero(meet(obox[what])):
                s, j = links[i]
                # the fingers reach around the object's handle after the approach
                hand = (j in self.hand[s] or j == self.tcp[s]) and segment != "approach"
                if (what == "torso" and j in self.on_torso) or (what == "object" and hand):
                    continue
                if self._near(r, j, body, -1):
                    return f"the {s} arm touches the {what}"
        nr = len(self.links["right"])
        br, bl = box[:nr], box[nr:]
        pairs = np.all((br[:, None, 0] <= bl[None, :, 1] + m) & (bl[None, :, 0] <= br[:, None, 1] + m), axis=2)
        for a, b in zip(*np.nonzero(pairs), strict=True):
            if self._near(r, self.links["right"][a], r, self.links["left"][b]):
                return "the arms touch each other"
        if held:
            ob = obox["object"]

            def near_box(w: str) -> bool:
                bb = obox[w]
                return bool(np.all(ob[0] <= bb[1] + m) and np.all(bb[0] <= ob[1] + m))

            first_or_last = (segment == "lift" and k < n // 5) or (segment == "lower" and k > n - n // 5)
            if not first_or_last and near_box("table") and self._near(self.body, -1, table, -1):
                return "the object touches the table"
            if near_box("torso") and self._near(self.body, -1, r, -1):
                return "the object touches the torso"
        return None
